"""The numpy runtime against torch eager on the same weights, the controller step and the live step,
on 1 and 2 threads, idle and under a competing CPU load.

    python benchmarks/bench_runtime.py [--rounds 6] [--threads 1 2] [--load 2] [--steps 300] [--no-live]

Every part runs twice: idle (other jobs on a shared machine included) and under load, with
`--load` busy-loop processes this benchmark starts itself (benchmarks/cpu_load.py: bounded in
time, stopped at the end). In each, every thread count in `--threads` is measured, numpy's
OpenBLAS (`core.blas_threads`) and torch (`torch.set_num_threads`) set alike.

1. Paper-size network (8 experts, 512 hidden, 734 + 130 -> 588; random weights, the same for
   both): per-frame time for 1 character (numpy `runtime.network.Runtime`, `runtime.network.forward`,
   torch eager `training.model.MixtureOfExperts` under inference_mode, and torch the reference's
   way: blend the expert weights by the gating output, then a normal layer); 10 characters: one
   batched numpy pass against 10 sequential torch calls and against torch's own batched call;
   same-run references (a 2048^3 matmul's GFLOP/s, a 32 MiB GEMV's GB/s); where the numpy time
   goes (idle only). Variants and thread counts are timed in interleaved rounds (median of round
   medians), so load from other jobs hits all of them alike. Ratios: numpy at the runtime's
   setting (`blas_threads.RUNTIME_THREADS`) against the best torch of the same run and condition
   (its faster thread count and way), and at equal thread counts.
2. The whole `Controller.step` (inputs, style, network, root, phases, pose, foot IK, ball) for 1 and
   10 characters with the default bundle: mean / median / p95 ms per step, as a fraction of a
   30 Hz frame (33.3 ms).
3. The live step in Blender (bpy): `LiveSession.tick` on a CMU armature (input, controller, pose
   written), the thread count set through the session's own hook.
Numbers only, no asserts on time.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from cpu_load import conditions, cpu_load, machine_load  # noqa: E402

from addon.core import blas_threads  # noqa: E402
from addon.core.runtime import network  # noqa: E402
from addon.core.bundle import Bundle  # noqa: E402
from addon.core.runtime.controller import Controller  # noqa: E402
from addon.core.runtime.network import Runtime  # noqa: E402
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


def use_threads(threads: int) -> None:
    """numpy's OpenBLAS and torch's intra-op pool both on `threads`."""
    import torch

    blas_threads.set_threads(threads)
    if torch.get_num_threads() != threads:
        torch.set_num_threads(threads)


def interleaved(fns: dict, rounds: int, reps: int = 20, settle: float = 0.2) -> dict:
    """Median seconds of one call for each function: `rounds` rounds, each running every function in
    turn, untimed for `settle` seconds, then timed up to `reps` times (fewer for slow calls: as
    many as ran in the settle time, at least 5); the median of the round medians. A value may be
    (threads, fn): both libraries are set to that many threads first. The untimed part outlasts
    the other library's idle threads: OpenBLAS's workers spin for about 2^28 cycles (~0.1 s)
    after a call and would take a core from torch's threads (and the reverse)."""
    samples = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            if isinstance(fn, tuple):
                use_threads(fn[0])
                fn = fn[1]
            started, calls = time.perf_counter(), 0
            while time.perf_counter() - started < settle:
                fn()
                calls += 1
            times = []
            for _ in range(max(5, min(reps, calls))):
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


FRAME_MS = 1000.0 / 30.0


def spread(samples) -> dict:
    a = np.asarray(samples) * 1e3
    return {"mean": float(a.mean()), "median": float(np.median(a)), "p95": float(np.percentile(a, 95))}


def controller_steps(bundle, skeleton, threads: int, characters: int, style, steps: int) -> dict:
    """ms per `Controller.step` (each step timed; mean, median, p95) on `threads` BLAS threads, and
    the inputs + network part alone (median)."""
    with blas_threads.limited(threads):
        controller = Controller(bundle, skeleton, characters=characters, style=style)
        controls = {"move_x": 0.8, "turn": 0.1, "dribble_y": 0.5}
        for _ in range(30):
            controller.step(1 / 30, controls)
        samples = []
        for _ in range(steps):
            t = time.perf_counter()
            controller.step(1 / 30, controls)
            samples.append(time.perf_counter() - t)
        network_s = timed(lambda: controller.runtime.forward(
            *controller.runtime.normalise(*controller.build_inputs())), 60)
    return {**spread(samples), "network": network_s * 1e3}


class LiveScene:
    """A CMU armature imported by the add-on's own operator (a tmp copy of 06_02), for `LiveSession`
    ticks as the Live panel runs them: input, controller step, pose written into Blender."""

    def __init__(self, clip: Path):
        import shutil

        import bpy

        import addon
        from addon.blender.data import network as network_data

        self.bpy = bpy
        if not hasattr(bpy.types.Scene, "courtside"):
            addon.register()
        self.folder = tempfile.mkdtemp(prefix="courtside-bench-")
        shutil.copy2(clip, Path(self.folder) / clip.name)
        bpy.ops.wm.read_factory_settings(use_empty=True)
        status = bpy.ops.courtside.import_clips(files=[{"name": clip.name}], directory=f"{self.folder}/")
        assert status == {'FINISHED'}, status
        self.armature = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
        self.bundle = network_data.load_network(network_data.default_network_path())

    def ticks(self, threads: int, steps: int) -> dict:
        """ms per tick on `threads` BLAS threads (the session's own `blas_threads.runtime()` hook),
        ticks paced at 30 Hz (a tick, then sleep to the next frame), as in Blender."""
        from addon.blender.jobs.live import STEP_S, LiveSession

        saved = blas_threads.RUNTIME_THREADS
        blas_threads.RUNTIME_THREADS = threads
        try:
            session = LiveSession(self.bundle, [self.armature], scene=self.bpy.context.scene).start()
            session.pressed.add("W")
            samples = []
            due = time.perf_counter()
            for i in range(30 + steps):  # paced at 30 Hz like the Live panel's timer: idle between ticks
                t = time.perf_counter()
                session.tick(STEP_S)
                if i >= 30:
                    samples.append(time.perf_counter() - t)
                due += STEP_S
                wait = due - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
                else:
                    due = time.perf_counter()
            parts = session.mean_ms()
            session.stop()
        finally:
            blas_threads.RUNTIME_THREADS = saved
        return {**spread(samples), "input": parts[0], "controller": parts[1], "pose": parts[2]}

    def close(self):
        import shutil

        shutil.rmtree(self.folder, ignore_errors=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=6, help="interleaved timing rounds")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2],
                        help="thread counts for numpy's OpenBLAS and torch alike, each measured")
    parser.add_argument("--load", type=int, default=2,
                        help="busy-loop processes for the 'under load' column (0: idle only)")
    parser.add_argument("--model", default=str(REPO / "presets" / "models" / "default.npz"))
    parser.add_argument("--steps", type=int, default=300, help="controller steps / live ticks to time")
    parser.add_argument("--no-live", action="store_true", help="skip the Blender live step (needs bpy)")
    args = parser.parse_args(argv)

    import torch

    start_threads = (blas_threads.get_threads(), torch.get_num_threads())
    print(f"numpy {np.__version__} (OpenBLAS: {blas_threads.library() or 'not found: threads not set'}; "
          f"default threads {start_threads[0]}), torch {torch.__version__} (default threads {start_threads[1]}); "
          f"{machine_load()}")
    threads = list(dict.fromkeys(args.threads))
    chosen = blas_threads.RUNTIME_THREADS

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
        ("1 character", "numpy runtime.network.forward", lambda: network.forward(bundle, x1, g1), 1),
        ("1 character", "torch eager (all experts, mixed)", torch_one, 1),
        ("1 character", "torch eager, reference blend", torch_one_reference, 1),
        ("10 characters", "numpy Runtime, one batched pass", lambda: runtime.forward(x10, g10), 10),
        ("10 characters", "torch eager, 10 sequential calls", torch_ten_sequential, 10),
        ("10 characters", "torch reference blend, 10 calls", torch_ten_reference, 10),
        ("10 characters", "torch eager, one batched call", torch_ten_batched, 10),
    ]
    a = rng.normal(size=(2048, 2048)).astype(np.float32)
    b = rng.normal(size=(2048, 2048)).astype(np.float32)
    stream = rng.normal(size=(8192, 1024)).astype(np.float32)  # 32 MiB, read once by a GEMV
    vector = rng.normal(size=1024).astype(np.float32)

    default = skeleton = None
    if Path(args.model).is_file():
        from addon.core.bundle import load_bundle
        from addon.core.runtime.rig import skeleton_for_bundle

        default = load_bundle(Path(args.model))
        skeleton = skeleton_for_bundle(default)
    live = None
    if not args.no_live and default is not None:
        clip = REPO.parent / "shared" / "data" / "cmu" / "06_02.bvh"
        try:
            live = LiveScene(clip) if clip.is_file() else None
        except ImportError as error:
            print(f"no live step: {error}")

    net, refs, steps, ticks = {}, {}, {}, {}
    columns = [(cond, t) for cond, _ in conditions(args.load) for t in threads]
    for cond, processes in conditions(args.load):
        with cpu_load(processes):
            print(f"\n== {cond}{f' ({processes} busy-loop processes started by this benchmark)' if processes else ''}; "
                  f"{machine_load()}")
            fns = {(t, name): (t, fn) for t in threads for _, name, fn, _ in rows}
            for key, value in interleaved(fns, args.rounds).items():
                net[(cond,) + key] = value
            for key, value in interleaved({(t, k): (t, fn) for t in threads for k, fn in
                                           (("matmul", lambda: a @ b), ("gemv", lambda: stream @ vector))},
                                          3, reps=5, settle=0.1).items():
                refs[(cond,) + key] = value
            if cond == "idle":
                for t in threads:
                    use_threads(t)
                    for label, x, g in (("1 character", x1, g1), ("10 characters", x10, g10)):
                        parts = profile(runtime, x, g, max(args.rounds // 2, 3))
                        print(f"numpy pass, {label}, {t} thread(s): "
                              + ", ".join(f"{k} {v * 1e3:.3f}" for k, v in parts.items()) + " ms")
            if default is not None:
                for t in threads:
                    for characters, style in ((1, None), (1, "loose"), (10, None)):
                        steps[(cond, t, characters, style)] = controller_steps(default, skeleton, t, characters,
                                                                               style, args.steps)
                    if live is not None:
                        ticks[(cond, t)] = live.ticks(t, args.steps)
    use_threads(start_threads[0])
    torch.set_num_threads(start_threads[1])
    if live is not None:
        live.close()

    def head(width=36):
        return f"{'':{width}} " + " ".join(f"{c + ' ' + str(t) + 't':>11}" for c, t in columns)

    print(f"\n-- network, ms per frame (same-run interleaved medians); 't' = threads for numpy's OpenBLAS and torch")
    print(head(51))
    for group, name, _, _ in rows:
        print(f"{group:14} {name:36} " + " ".join(f"{net[(c, t, name)] * 1e3:11.3f}" for c, t in columns))
    print(f"{'same-run 2048^3 matmul GFLOP/s':51} "
          + " ".join(f"{2 * 2048 ** 3 / refs[(c, t, 'matmul')] / 1e9:11.1f}" for c, t in columns))
    print(f"{'same-run 32 MiB GEMV GB/s':51} "
          + " ".join(f"{stream.nbytes / refs[(c, t, 'gemv')] / 1e9:11.1f}" for c, t in columns))

    print(f"\n-- ratios, each against the baseline measured in the same run (numpy on {chosen} thread(s), the "
          f"runtime's setting; 'best torch' = the faster of torch's {', '.join(map(str, threads))} thread(s) "
          f"and of its two ways)")
    for cond, _ in conditions(args.load):
        def best(names, cond=cond):
            return min(net[(cond, t, n)] for t in threads for n in names)

        one = net[(cond, chosen, "numpy Runtime")]
        ten = net[(cond, chosen, "numpy Runtime, one batched pass")]
        one_torch1 = min(net[(cond, 1, n)] for n in ("torch eager (all experts, mixed)",
                                                      "torch eager, reference blend")) if 1 in threads else None
        print(f"{cond}: 1 character numpy {one * 1e3:.3f} ms: {best(['torch eager (all experts, mixed)', 'torch eager, reference blend']) / one:.2f}x "
              f"best torch" + (f", {one_torch1 / one:.2f}x torch on 1 thread" if one_torch1 else "")
              + f"; 10 characters numpy {ten * 1e3:.3f} ms: "
              f"{best(['torch eager, 10 sequential calls', 'torch reference blend, 10 calls']) / ten:.2f}x best 10 "
              f"sequential torch calls, {best(['torch eager, one batched call']) / ten:.2f}x torch's own batched call")
        for t in threads:
            print(f"   same threads ({t}t): 1 character {min(net[(cond, t, n)] for n in ('torch eager (all experts, mixed)', 'torch eager, reference blend')) / net[(cond, t, 'numpy Runtime')]:.2f}x, "
                  f"10 sequential {min(net[(cond, t, n)] for n in ('torch eager, 10 sequential calls', 'torch reference blend, 10 calls')) / net[(cond, t, 'numpy Runtime, one batched pass')]:.2f}x, "
                  f"batched {net[(cond, t, 'torch eager, one batched call')] / net[(cond, t, 'numpy Runtime, one batched pass')]:.2f}x")

    if steps:
        print(f"\n-- Controller.step with {Path(args.model).name}, ms (mean / median / p95 of {args.steps} steps; "
              f"of a {FRAME_MS:.1f} ms frame)")
        for (cond, t, characters, style), r in steps.items():
            print(f"  {cond:5} {t}t {characters:2d} character(s){' style ' + style if style else '':12}: "
                  f"{r['mean']:6.2f} / {r['median']:6.2f} / {r['p95']:6.2f} ms ({r['mean'] / FRAME_MS:5.1%}), "
                  f"inputs + network {r['network']:.2f} ms")
    if ticks:
        print(f"\n-- live step in Blender (LiveSession.tick: input + controller + pose write), 1 character, ms "
              f"(mean / median / p95 of {args.steps} ticks paced at 30 Hz)")
        for (cond, t), r in ticks.items():
            print(f"  {cond:5} {t}t: {r['mean']:6.2f} / {r['median']:6.2f} / {r['p95']:6.2f} ms "
                  f"({r['mean'] / FRAME_MS:5.1%} of the frame; controller {r['controller']:.2f}, input "
                  f"{r['input']:.2f}, pose {r['pose']:.2f})")
        loaded = [r for (cond, t), r in ticks.items() if cond == "load" and t == chosen]
        if loaded:
            share = loaded[0]["mean"] / FRAME_MS
            print(f"  runtime setting {chosen} thread(s): under load {loaded[0]['mean']:.2f} ms = {share:.1%} of the "
                  f"frame (target under 1/3: {'met' if share < 1 / 3 else 'NOT met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
