"""Training throughput of the mixture of experts against a dense MLP of the same FLOPs per sample.

    python benchmarks/bench_training.py [--batch 32] [--seconds 5] [--device cpu|cuda] [--threads N]

Paper-size layout from FeatureLayout with 26 posture bones (734 inputs, 130 gating, 588 outputs),
8 experts of 512. The MoE computes every expert for every sample, so its FLOPs per sample are
8 x (734*512 + 512*512 + 512*588) multiply-adds plus the gating network; the dense MLP's two hidden
layers get the width H that gives the same count. Both train in the same process, alternating in
rounds, with the same batch, dropout and optimiser (AdamW): samples/s of forward + backward + step.
The target is MoE / dense >= 0.6.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from addon.core.features import FeatureLayout  # noqa: E402
from training.model import Dense, MixtureOfExperts  # noqa: E402


def moe_macs(i, g, o, experts=8, hidden=512, gating_hidden=128) -> int:
    motion = experts * (i * hidden + hidden * hidden + hidden * o)
    gating = g * gating_hidden + gating_hidden * gating_hidden + gating_hidden * experts
    blend = 3 * experts * (hidden + hidden + o)  # mixing the K results and the biases
    return motion + gating + blend


def dense_width(i, o, macs) -> int:
    """H with i*H + H*H + H*o = macs."""
    return int(round((-(i + o) + math.sqrt((i + o) ** 2 + 4 * macs)) / 2))


class DenseMLP(nn.Module):
    def __init__(self, i, h, o, dropout=0.3):
        super().__init__()
        self.layers = nn.ModuleList([Dense(i, h), Dense(h, h), Dense(h, o)])
        self.dropout = nn.Dropout(dropout)

    def forward(self, x, g=None):
        for k, layer in enumerate(self.layers):
            x = layer(self.dropout(x))
            if k < 2:
                x = F.elu(x)
        return x


def step_fn(model, x, g, y):
    optimiser = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=1e-2, fused=True)  # as the trainer

    def step():
        loss = F.mse_loss(model(x, g), y)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
    return step


def rate(step, batch, seconds, sync) -> float:
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        step()
        steps += 1
    sync()
    return steps * batch / (time.perf_counter() - start)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[32, 256])
    parser.add_argument("--seconds", type=float, default=4.0, help="per model per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=0)
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    sync = (lambda: torch.cuda.synchronize()) if device.type == "cuda" else (lambda: None)
    layout = FeatureLayout(tuple(f"bone{k}" for k in range(26)))
    i, g, o = layout.input_size, layout.gating_size, layout.output_size
    macs = moe_macs(i, g, o)
    width = dense_width(i, o, macs)
    print(f"layout {i} inputs, {g} gating, {o} outputs; MoE 8 x 512: {macs / 1e6:.2f} M multiply-adds per sample; "
          f"dense MLP of equal FLOPs: hidden {width} ({(i * width + width * width + width * o) / 1e6:.2f} M)")
    print(f"device {device}, torch {torch.__version__}, {torch.get_num_threads()} threads")
    for batch in args.batch:
        torch.manual_seed(0)
        x = torch.randn(batch, i, device=device)
        gate = torch.randn(batch, g, device=device)
        y = torch.randn(batch, o, device=device)
        moe = MixtureOfExperts(i, g, o).to(device).train()
        dense = DenseMLP(i, width, o).to(device).train()
        steps = {"moe": step_fn(moe, x, gate, y), "dense": step_fn(dense, x, gate, y)}
        for step in steps.values():  # warm up
            for _ in range(3):
                step()
        best = {name: 0.0 for name in steps}
        for _ in range(args.rounds):
            for name, step in steps.items():
                best[name] = max(best[name], rate(step, batch, args.seconds, sync))
        ratio = best["moe"] / best["dense"]
        print(f"batch {batch:>4}: MoE {best['moe']:>9.0f} samples/s ({best['moe'] * macs * 6 / 1e9:.1f} GFLOP/s), "
              f"dense {best['dense']:>9.0f} samples/s, ratio {ratio:.2f} "
              f"({'meets' if ratio >= 0.6 else 'MISSES'} the 0.6 target)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
