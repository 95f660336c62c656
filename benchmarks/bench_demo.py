"""`courtside demo`'s synthesis and bake against real time (the motion's own duration).

The demo's work, in this process: the shipped showcase preset (14 s) run by the shipped network in
the `subtle` style (`core.synthesis.synthesize`), then baked onto a fresh armature in Blender
(`blender.jobs.bake.bake_take`: Action, NLA strip, ball, signal curves). Repeated; prints each part,
the median and the speed-up over real time. Then the whole command end to end (a subprocess,
files and contact sheet included) once, for the wall time a user waits.

Each at every BLAS thread count in --threads (set through `blas_threads.RUNTIME_THREADS`, which
the synthesis reads; 1 is the product's setting), idle and under --load busy-loop processes the
benchmark starts itself (benchmarks/cpu_load.py).

Run: python benchmarks/bench_demo.py [--repeat 5] [--threads 1 2] [--load 2] [--no-end-to-end]
Exits 1 when the idle median speed-up at the product setting is below 10x.
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import bpy  # noqa: E402

sys.path.insert(0, str(REPO / "benchmarks"))
from cpu_load import conditions, cpu_load, machine_load  # noqa: E402

import addon  # noqa: E402
from addon.blender.data import convert  # noqa: E402
from addon.blender.jobs.bake import bake_take  # noqa: E402
from addon.core import blas_threads  # noqa: E402
from addon.core.bundle import load_bundle  # noqa: E402
from addon.core.control_curves import load_control_preset  # noqa: E402
from addon.core.styles import get_style  # noqa: E402
from addon.core.synthesis import synthesize  # noqa: E402

MODEL = REPO / "presets" / "models" / "default.npz"


def demo_runs(bundle, curves, style, repeat: int) -> tuple[float, float, object]:
    """Median (synthesis, bake) seconds of `repeat` runs, and the take."""
    rows = []
    for _ in range(repeat):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        started = time.perf_counter()
        take = synthesize(bundle, curves, curves.duration, style).take
        synthesis = time.perf_counter() - started
        started = time.perf_counter()
        armature = convert.new_armature(bpy.context, take.skeleton, "Player")
        bake_take(bpy.context.scene, armature, take)
        baking = time.perf_counter() - started
        rows.append((synthesis, baking))
        print(f"  synthesis {synthesis * 1e3:7.1f} ms ({synthesis / take.frames * 1e3:.2f} ms/frame)   "
              f"bake {baking * 1e3:6.1f} ms   {take.duration / (synthesis + baking):5.1f}x real time")
    return statistics.median(r[0] for r in rows), statistics.median(r[1] for r in rows), take


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2],
                        help="BLAS thread counts for the synthesis (blas_threads.RUNTIME_THREADS), each measured")
    parser.add_argument("--load", type=int, default=2, help="busy-loop processes for the second run (0: idle only)")
    parser.add_argument("--no-end-to-end", action="store_true")
    args = parser.parse_args()
    addon.register()
    bundle = load_bundle(MODEL)
    curves = load_control_preset("showcase")
    style = get_style("subtle")
    product = blas_threads.RUNTIME_THREADS
    speeds = {}
    for cond, processes in conditions(args.load):
        with cpu_load(processes):
            print(f"== {cond}{f' ({processes} busy-loop processes started by this benchmark)' if processes else ''}; "
                  f"{machine_load()}")
            for threads in dict.fromkeys(args.threads):
                blas_threads.RUNTIME_THREADS = threads
                print(f" {threads} BLAS thread(s){' (the product setting)' if threads == product else ''}:")
                try:
                    synthesis, baking, take = demo_runs(bundle, curves, style, args.repeat)
                finally:
                    blas_threads.RUNTIME_THREADS = product
                speed = take.duration / (synthesis + baking)
                speeds[(cond, threads)] = speed
                print(f" median: {take.frames} frames ({take.duration:.1f} s of motion): synthesis {synthesis:.3f} s + "
                      f"bake {baking:.3f} s = {synthesis + baking:.3f} s -> {speed:.1f}x faster than real time")
            if not args.no_end_to_end:
                with tempfile.TemporaryDirectory() as tmp:
                    started = time.perf_counter()
                    subprocess.run([sys.executable, "-m", "courtside", "demo", "--out", tmp], cwd=REPO, check=True,
                                   capture_output=True)
                    print(f" courtside demo end to end ({product} BLAS thread(s); Blender start, files, USD check, "
                          f"12 Workbench renders): {time.perf_counter() - started:.1f} s")
    print("\n" + "; ".join(f"{c} {t} thread(s): {v:.1f}x" for (c, t), v in speeds.items())
          + " faster than real time (target 10x idle)")
    return 0 if speeds.get(("idle", product), 0) >= 10 else 1


if __name__ == "__main__":
    sys.exit(main())
