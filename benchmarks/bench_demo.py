"""`courtside demo`'s synthesis and bake against real time (the motion's own duration).

The demo's work, in this process: the shipped showcase preset (14 s) run by the shipped network in
the `subtle` style (`core.synthesis.synthesize`), then baked onto a fresh armature in Blender
(`blender.bake.bake_take`: Action, NLA strip, ball, signal curves). Repeated; prints each part,
the median and the speed-up over real time. Then the whole command end to end (a subprocess,
files and contact sheet included) once, for the wall time a user waits.

Run: python benchmarks/bench_demo.py [--repeat 5]
Exits 1 when the median speed-up is below 10x.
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

import addon  # noqa: E402
from addon.blender import convert  # noqa: E402
from addon.blender.bake import bake_take  # noqa: E402
from addon.core.bundle import load_bundle  # noqa: E402
from addon.core.control_curves import load_control_preset  # noqa: E402
from addon.core.styles import get_style  # noqa: E402
from addon.core.synthesis import synthesize  # noqa: E402

MODEL = REPO / "presets" / "models" / "default.npz"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    addon.register()
    bundle = load_bundle(MODEL)
    curves = load_control_preset("showcase")
    style = get_style("subtle")
    rows = []
    for _ in range(args.repeat):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        started = time.perf_counter()
        take = synthesize(bundle, curves, curves.duration, style).take
        synthesis = time.perf_counter() - started
        started = time.perf_counter()
        armature = convert.new_armature(bpy.context, take.skeleton, "Player")
        bake_take(bpy.context.scene, armature, take)
        baking = time.perf_counter() - started
        rows.append((synthesis, baking))
        print(f"synthesis {synthesis * 1e3:7.1f} ms ({synthesis / take.frames * 1e3:.2f} ms/frame)   "
              f"bake {baking * 1e3:6.1f} ms   {take.duration / (synthesis + baking):5.1f}x real time")
    synthesis = statistics.median(r[0] for r in rows)
    baking = statistics.median(r[1] for r in rows)
    speed = take.duration / (synthesis + baking)
    print(f"median: {take.frames} frames ({take.duration:.1f} s of motion): synthesis {synthesis:.3f} s + bake "
          f"{baking:.3f} s = {synthesis + baking:.3f} s -> {speed:.1f}x faster than real time (target 10x)")
    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        subprocess.run([sys.executable, "-m", "courtside", "demo", "--out", tmp], cwd=REPO, check=True,
                       capture_output=True)
        print(f"courtside demo end to end (Blender start, files, USD check, 12 Workbench renders): "
              f"{time.perf_counter() - started:.1f} s")
    return 0 if speed >= 10 else 1


if __name__ == "__main__":
    sys.exit(main())
