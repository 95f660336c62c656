"""The numpy runtime against torch eager on the same weights, and the whole controller step.

    python benchmarks/bench_runtime.py [--repeats 200] [--threads N] [--model presets/models/default.npz]

1. Paper-size network (8 experts, 512 hidden, 734 + 130 -> 588; random weights, the same for
   both): per-frame time for 1 character (numpy `controller.Runtime`, `core.network.forward`,
   torch eager `training.model.MixtureOfExperts` in eval / no_grad), with the expert weights read
   per frame / time as GB/s; then 10 characters: one batched numpy pass against 10 sequential
   torch calls (and torch batched), with GFLOP/s as a fraction of a same-run large numpy matmul.
2. The whole `Controller.step` (inputs, style, network, root, phases, pose, foot IK, ball) for 1 and
   10 characters with the default bundle, as a fraction of a 30 Hz frame (33.3 ms).
Numbers only, no asserts on time.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from addon.core import network  # noqa: E402
from addon.core.bundle import Bundle  # noqa: E402
from addon.core.controller import Controller, Runtime  # noqa: E402
from addon.core.features import FeatureLayout  # noqa: E402


def paper_bundle(seed: int = 0) -> Bundle:
    layout = FeatureLayout(tuple(f"bone{i}" for i in range(26)))
    assert (layout.input_size, layout.gating_size, layout.output_size) == (734, 130, 588)
    rng = np.random.default_rng(seed)

    def uniform(*shape):
        bound = np.sqrt(6.0 / (shape[-2] + shape[-1]))
        return rng.uniform(-bound, bound, size=shape).astype(np.float32)

    weights = {}
    for i, (a, b) in enumerate([(130, 128), (128, 128), (128, 8)]):
        weights[f"gating.{i}.weight"], weights[f"gating.{i}.bias"] = uniform(a, b), np.zeros(b, np.float32)
    for i, (a, b) in enumerate([(734, 512), (512, 512), (512, 588)]):
        weights[f"motion.{i}.weight"], weights[f"motion.{i}.bias"] = uniform(8, a, b), np.zeros((8, b), np.float32)
    for name, size in (("x", 734), ("g", 130), ("y", 588)):
        weights[f"norm.{name}_mean"] = np.zeros(size, np.float32)
        weights[f"norm.{name}_std"] = np.ones(size, np.float32)
    return Bundle(Path("paper-size"), weights, {"layout": layout.to_json()}, layout, "float32")


def torch_twin(bundle: Bundle):
    import torch

    from training.model import MixtureOfExperts

    L = bundle.layout
    model = MixtureOfExperts(L.input_size, L.gating_size, L.output_size, 8, (512, 512), (128, 128), dropout=0.0)
    with torch.no_grad():
        for layer, (w, b) in zip(model.gating.layers, bundle.layers("gating")):
            layer.weight.copy_(torch.from_numpy(w.T))
            layer.bias.copy_(torch.from_numpy(b))
        for layer, (w, b) in zip(model.motion.layers, bundle.layers("motion")):
            layer.weight.copy_(torch.from_numpy(w).permute(1, 0, 2))
            layer.bias.copy_(torch.from_numpy(b))
    return model.eval()


def timed(fn, repeats: int, warmup: int = 10) -> float:
    """Median seconds of one call."""
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t)
    return statistics.median(samples)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    parser.add_argument("--model", default=str(REPO / "presets" / "models" / "default.npz"))
    parser.add_argument("--steps", type=int, default=300, help="controller steps to time")
    args = parser.parse_args(argv)

    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"numpy {np.__version__}, torch {torch.__version__} ({torch.get_num_threads()} threads)")

    bundle = paper_bundle()
    runtime = Runtime(bundle)
    model = torch_twin(bundle)
    rng = np.random.default_rng(1)
    x1, g1 = rng.normal(size=(1, 734)).astype(np.float32), rng.normal(size=(1, 130)).astype(np.float32)
    x10, g10 = rng.normal(size=(10, 734)).astype(np.float32), rng.normal(size=(10, 130)).astype(np.float32)
    with torch.no_grad():
        error = np.abs(runtime.forward(x10, g10) - model(torch.from_numpy(x10), torch.from_numpy(g10)).numpy()).max()
    weight_bytes = runtime.weight_bytes
    flops_row = runtime.flops_per_row  # every expert runs
    print(f"\npaper-size network: 8 experts, 734 -> 512 -> 512 -> 588 (+ gating 130 -> 128 -> 128 -> 8); "
          f"{weight_bytes / 2 ** 20:.1f} MiB of expert weights, {flops_row / 1e6:.1f} MFLOP per row; "
          f"numpy vs torch max |difference| {error:.1e}")

    tx1, tg1 = torch.from_numpy(x1), torch.from_numpy(g1)
    tx10, tg10 = torch.from_numpy(x10), torch.from_numpy(g10)

    def torch_one():
        with torch.no_grad():
            model(tx1, tg1)

    def torch_ten_sequential():
        with torch.no_grad():
            for i in range(10):
                model(tx10[i:i + 1], tg10[i:i + 1])

    def torch_ten_batched():
        with torch.no_grad():
            model(tx10, tg10)

    rows = [
        ("1 character", "numpy Runtime", timed(lambda: runtime.forward(x1, g1), args.repeats), 1),
        ("1 character", "numpy core.network.forward", timed(lambda: network.forward(bundle, x1, g1), args.repeats), 1),
        ("1 character", "torch eager", timed(torch_one, args.repeats), 1),
        ("10 characters", "numpy Runtime, one batched pass", timed(lambda: runtime.forward(x10, g10), args.repeats), 10),
        ("10 characters", "torch eager, 10 sequential calls", timed(torch_ten_sequential, max(args.repeats // 4, 20)), 10),
        ("10 characters", "torch eager, one batched call", timed(torch_ten_batched, args.repeats), 10),
    ]
    a = rng.normal(size=(2048, 2048)).astype(np.float32)
    b = rng.normal(size=(2048, 2048)).astype(np.float32)
    matmul = timed(lambda: a @ b, 10, warmup=2)
    peak = 2 * 2048 ** 3 / matmul / 1e9
    print(f"same-run numpy matmul 2048^3 float32: {peak:.1f} GFLOP/s\n")
    print(f"{'':14} {'implementation':36} {'ms / frame':>10} {'GB/s':>7} {'GFLOP/s':>8} {'of matmul':>9}")
    for group, name, seconds, count in rows:
        sequential = "sequential" in name
        reads = weight_bytes * (count if sequential else 1)
        gflops = flops_row * count / seconds / 1e9
        print(f"{group:14} {name:36} {seconds * 1e3:10.3f} {reads / seconds / 1e9:7.2f} {gflops:8.2f} "
              f"{gflops / peak:9.1%}")
    one_np, one_torch = rows[0][2], rows[2][2]
    ten_np, ten_seq = rows[3][2], rows[4][2]
    print(f"\n1 character: numpy {one_torch / one_np:.2f}x the speed of torch eager (target >= 1)")
    print(f"10 characters: one numpy batched pass {ten_seq / ten_np:.2f}x faster than 10 sequential torch calls "
          f"(target >= 4)")

    model_path = Path(args.model)
    if not model_path.is_file():
        print(f"\n{model_path} not found: no controller timing")
        return 0
    from addon.core.bundle import load_bundle
    from addon.core.controller import skeleton_for_bundle

    default = load_bundle(model_path)
    skeleton = skeleton_for_bundle(default)
    print(f"\ncontroller step with {model_path.name} ({default.experts} experts, "
          f"{default.layers('motion')[0][0].shape[2]} hidden, {default.layout.input_size} + "
          f"{default.layout.gating_size} -> {default.layout.output_size}):")
    for characters, style in ((1, None), (1, "loose"), (10, None)):
        controller = Controller(default, skeleton, characters=characters, style=style)
        controls = {"move_x": 0.8, "turn": 0.1, "dribble_y": 0.5}
        for _ in range(30):
            controller.step(1 / 30, controls)
        started = time.perf_counter()
        for _ in range(args.steps):
            controller.step(1 / 30, controls)
        per_step = (time.perf_counter() - started) / args.steps
        forward = timed(lambda: controller.runtime.forward(
            *controller.runtime.normalise(*controller.build_inputs())), 100)
        print(f"  {characters:2d} character(s){' style ' + style if style else '':12}: {per_step * 1e3:6.2f} ms per step "
              f"({per_step / (1 / 30):.1%} of 33.3 ms; {per_step / characters * 1e3:.2f} ms per character), "
              f"of which inputs + network {forward * 1e3:.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
