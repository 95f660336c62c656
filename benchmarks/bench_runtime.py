"""The numpy runtime against torch eager on the same weights, and the whole controller step.

    python benchmarks/bench_runtime.py [--rounds 10] [--threads N] [--model presets/models/default.npz]

1. Paper-size network (8 experts, 512 hidden, 734 + 130 -> 588; random weights, the same for
   both), same thread count for numpy's OpenBLAS and torch (default: torch's, the core count):
   per-frame time for 1 character (numpy `controller.Runtime`, `core.network.forward`, torch
   eager `training.model.MixtureOfExperts` under inference_mode, and torch the reference's way:
   blend the expert weights by the gating output, then a normal layer), with the expert weights
   read per frame / time as GB/s against a same-run GEMV streaming rate; then 10 characters: one
   batched numpy pass against 10 sequential torch calls (and torch batched), with GFLOP/s as a
   fraction of a same-run large numpy matmul; and where the numpy time goes (gating, the three
   products, the rest). Variants are timed in interleaved rounds (median of round medians), so
   load from other jobs hits all of them alike.
2. The whole `Controller.step` (inputs, style, network, root, phases, pose, foot IK, ball) for 1 and
   10 characters with the default bundle, as a fraction of a 30 Hz frame (33.3 ms).
Numbers only, no asserts on time.
"""
from __future__ import annotations

import argparse
import ctypes
import glob
import os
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


def torch_reference_style(bundle: Bundle, model):
    """Torch the reference implementation's way, one character per call: blend each layer's
    experts by the gating output, W = sum_k w_k W_k and b = sum_k w_k b_k (one (1, K) x (K, in*out)
    product, the fastest torch blend measured: einsum and weighted sums were slower), then a
    normal layer. The same weights and results as `model` (to 1e-6)."""
    import torch
    import torch.nn.functional as F

    layers = [(torch.from_numpy(np.ascontiguousarray(w.reshape(w.shape[0], -1))), (w.shape[1], w.shape[2]),
               torch.from_numpy(b)) for w, b in bundle.layers("motion")]

    def forward(x, g):
        w = model.gating(g)  # (1, K)
        h = x
        for i, (stack, shape, bias) in enumerate(layers):
            h = torch.addmm(w @ bias, h, (w @ stack).view(shape))
            if i < len(layers) - 1:
                h = F.elu(h)
        return h

    return forward


def blas_threads(count: int | None = None) -> int | None:
    """numpy's OpenBLAS thread count (set it first when `count` is given); None where the library's
    functions are not found (another BLAS). Benchmark only: the runtime never touches threads."""
    folder = Path(np.__file__).resolve().parent
    for path in sorted(glob.glob(str(folder.parent / "numpy.libs" / "*openblas*"))
                       + glob.glob(str(folder / ".dylibs" / "*openblas*"))):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for suffix in ("64_", ""):
            get = getattr(lib, f"openblas_get_num_threads{suffix}", None)
            put = getattr(lib, f"openblas_set_num_threads{suffix}", None)
            if get is not None and put is not None:
                if count:
                    put(int(count))
                return int(get())
    return None


def interleaved(fns: dict, rounds: int, reps: int = 20, settle: float = 0.2) -> dict:
    """Median seconds of one call for each function: `rounds` rounds, each running every function in
    turn, untimed for `settle` seconds, then timed `reps` times; the median of the round medians.
    The untimed part outlasts the other library's idle threads: OpenBLAS's workers spin for about
    2^28 cycles (~0.1 s) after a call and would take a core from torch's threads (and the reverse)."""
    samples = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            started = time.perf_counter()
            while time.perf_counter() - started < settle:
                fn()
            times = []
            for _ in range(reps):
                t = time.perf_counter()
                fn()
                times.append(time.perf_counter() - t)
            samples[name].append(statistics.median(times))
    return {name: statistics.median(v) for name, v in samples.items()}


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


def profile(runtime: Runtime, x: np.ndarray, g: np.ndarray, rounds: int) -> dict:
    """Where one numpy pass goes: the gating network, each layer's product alone (on the pass's own
    inputs and buffers) and the rest (the gated inputs z, ELU, copies, Python; also what the
    products lose to caches emptied by the pass) = whole - those."""
    runtime.forward(x, g)
    work = runtime._workspace(len(x))
    fns = {"whole pass": lambda: runtime.forward(x, g), "gating": lambda: runtime._gate(g, work)}
    for i, w in enumerate(runtime.motion):
        if len(x) == 1:
            fns[f"product {i}"] = lambda w=w, z=work.z[i], y=work.y[i]: np.matmul(w, z[0], out=y[:, 0])
        else:
            fns[f"product {i}"] = lambda w=w, z=work.z[i], y=work.y[i]: np.matmul(w, z.T, out=y)
    times = interleaved(fns, rounds)
    times["rest"] = times["whole pass"] - sum(v for k, v in times.items() if k != "whole pass")
    return times


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=10, help="interleaved timing rounds")
    parser.add_argument("--threads", type=int, default=0,
                        help="threads for numpy's OpenBLAS and for torch alike (0: torch's default)")
    parser.add_argument("--model", default=str(REPO / "presets" / "models" / "default.npz"))
    parser.add_argument("--steps", type=int, default=300, help="controller steps to time")
    args = parser.parse_args(argv)

    import torch

    threads = args.threads or torch.get_num_threads()
    torch.set_num_threads(threads)
    blas = blas_threads(threads)
    print(f"numpy {np.__version__} (OpenBLAS threads: {blas if blas else 'unknown, not set'}), "
          f"torch {torch.__version__} ({torch.get_num_threads()} threads), {os.cpu_count()} CPUs")

    bundle = paper_bundle()
    runtime = Runtime(bundle)
    model = torch_twin(bundle)
    reference = torch_reference_style(bundle, model)
    rng = np.random.default_rng(1)
    x10, g10 = rng.normal(size=(10, 734)).astype(np.float32), rng.normal(size=(10, 130)).astype(np.float32)
    x1, g1 = x10[:1].copy(), g10[:1].copy()
    tx10, tg10 = torch.from_numpy(x10), torch.from_numpy(g10)
    tx1, tg1 = tx10[:1], tg10[:1]
    with torch.inference_mode():
        expected = model(tx10, tg10).numpy()
        blended = np.concatenate([reference(tx10[i:i + 1], tg10[i:i + 1]).numpy() for i in range(10)])
    error = max(np.abs(runtime.forward(x10, g10) - expected).max(),
                max(np.abs(runtime.forward(x10[i:i + 1], g10[i:i + 1]) - expected[i:i + 1]).max() for i in range(10)))
    weight_bytes = runtime.weight_bytes
    flops_row = runtime.flops_per_row  # every expert runs
    print(f"\npaper-size network: 8 experts, 734 -> 512 -> 512 -> 588 (+ gating 130 -> 128 -> 128 -> 8); "
          f"{weight_bytes / 2 ** 20:.1f} MiB of expert weights, {flops_row / 1e6:.1f} MFLOP per row; "
          f"numpy vs torch max |difference| {error:.1e} (torch reference-style blend vs torch "
          f"{np.abs(blended - expected).max():.1e})")

    def torch_one():
        with torch.inference_mode():
            model(tx1, tg1)

    def torch_one_reference():
        with torch.inference_mode():
            reference(tx1, tg1)

    def torch_ten_sequential():
        with torch.inference_mode():
            for i in range(10):
                model(tx10[i:i + 1], tg10[i:i + 1])

    def torch_ten_reference():
        with torch.inference_mode():
            for i in range(10):
                reference(tx10[i:i + 1], tg10[i:i + 1])

    def torch_ten_batched():
        with torch.inference_mode():
            model(tx10, tg10)

    rows = [
        ("1 character", "numpy Runtime", lambda: runtime.forward(x1, g1), 1),
        ("1 character", "numpy core.network.forward", lambda: network.forward(bundle, x1, g1), 1),
        ("1 character", "torch eager (all experts, mixed)", torch_one, 1),
        ("1 character", "torch eager, reference blend", torch_one_reference, 1),
        ("10 characters", "numpy Runtime, one batched pass", lambda: runtime.forward(x10, g10), 10),
        ("10 characters", "torch eager, 10 sequential calls", torch_ten_sequential, 10),
        ("10 characters", "torch reference blend, 10 calls", torch_ten_reference, 10),
        ("10 characters", "torch eager, one batched call", torch_ten_batched, 10),
    ]
    times = interleaved({name: fn for _, name, fn, _ in rows}, args.rounds)
    a = rng.normal(size=(2048, 2048)).astype(np.float32)
    b = rng.normal(size=(2048, 2048)).astype(np.float32)
    stream = rng.normal(size=(8192, 1024)).astype(np.float32)  # 32 MiB, read once by a GEMV
    vector = rng.normal(size=1024).astype(np.float32)
    references = interleaved({"matmul": lambda: a @ b, "gemv": lambda: stream @ vector}, 3, reps=5, settle=0.1)
    peak = 2 * 2048 ** 3 / references["matmul"] / 1e9
    stream_rate = stream.nbytes / references["gemv"] / 1e9
    print(f"same-run numpy matmul 2048^3 float32: {peak:.1f} GFLOP/s; same-run GEMV over a 32 MiB matrix: "
          f"{stream_rate:.1f} GB/s\n")
    print(f"{'':14} {'implementation':36} {'ms / frame':>10} {'GB/s':>7} {'GFLOP/s':>8} {'of matmul':>9}")
    for group, name, _, count in rows:
        seconds = times[name]
        per_call = "calls" in name  # every call reads all the weights
        reads = weight_bytes * (count if per_call else 1)
        gflops = flops_row * count / seconds / 1e9
        print(f"{group:14} {name:36} {seconds * 1e3:10.3f} {reads / seconds / 1e9:7.2f} {gflops:8.2f} "
              f"{gflops / peak:9.1%}")
    one_np = times["numpy Runtime"]
    one_torch = min(times["torch eager (all experts, mixed)"], times["torch eager, reference blend"])
    ten_np = times["numpy Runtime, one batched pass"]
    ten_torch = min(times["torch eager, 10 sequential calls"], times["torch reference blend, 10 calls"])
    print(f"\n1 character: numpy {one_torch / one_np:.2f}x the speed of torch eager (the faster torch; target >= 1), "
          f"{weight_bytes / one_np / 1e9:.1f} GB/s of weights = {weight_bytes / one_np / 1e9 / stream_rate:.0%} "
          f"of the GEMV streaming rate")
    print(f"10 characters: one numpy batched pass {ten_torch / ten_np:.2f}x faster than 10 sequential torch calls "
          f"(the faster torch; target >= 4); against the reference-style blend "
          f"{times['torch reference blend, 10 calls'] / ten_np:.2f}x")

    for label, x, g in (("1 character", x1, g1), ("10 characters", x10, g10)):
        parts = profile(runtime, x, g, max(args.rounds // 2, 3))
        products = sum(v for k, v in parts.items() if k.startswith("product"))
        gflops = flops_row * len(x) / products / 1e9
        print(f"\nnumpy pass, {label}: " + ", ".join(f"{k} {v * 1e3:.3f}" for k, v in parts.items()) + " ms")
        print(f"  products {products * 1e3:.3f} ms: {weight_bytes / products / 1e9:.1f} GB/s, {gflops:.1f} GFLOP/s "
              f"= {gflops / peak:.0%} of the matmul")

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
