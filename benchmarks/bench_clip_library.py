"""Clip library speed against Blender's own BVH importer (io_anim_bvh), on the same file, same run.

(a) core read (read_bvh + clip_from_bvh) vs bpy.ops.import_anim.bvh       target ratio >= 10x
(b) courtside.import_clips (armature + Action via foreach_set) vs the same  target ratio >= 3x
and a check that both armatures show the same pose at every frame (max world difference, mm).

    python benchmarks/bench_clip_library.py [--file ../shared/data/cmu/06_13.bvh] [--runs 5]

Prints numbers only; no assertion on time (machines differ).
"""
from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))
DEFAULT_FILE = REPO_ROOT.parent / "shared" / "data" / "cmu" / "06_13.bvh"


@contextlib.contextmanager
def quiet():
    """Blender's importer prints per-joint notes; keep them out of the numbers."""
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            with contextlib.redirect_stdout(null):
                yield
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)


def median_seconds(function, runs: int, setup=None, warmup: int = 1) -> float:
    """Median wall time of `runs` calls, after `warmup` untimed ones (first calls import and allocate)."""
    for _ in range(warmup):
        if setup:
            setup()
        function()
    times = []
    for _ in range(runs):
        if setup:
            setup()
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def world_positions(bpy, obj, names, frames) -> np.ndarray:
    scene = bpy.context.scene
    bones = obj.pose.bones
    order = [bones.find(n) for n in names]
    heads = np.empty(len(bones) * 3, dtype=np.float32)
    out = np.empty((len(frames), len(names), 3))
    for i, frame in enumerate(frames):
        scene.frame_set(frame)
        bones.foreach_get("head", heads)
        world = np.array(obj.matrix_world)
        out[i] = heads.reshape(-1, 3)[order] @ world[:3, :3].T + world[:3, 3]
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--file", type=Path, default=DEFAULT_FILE)
    parser.add_argument("--runs", type=int, default=7, help="runs per measurement (median)")
    args = parser.parse_args(argv)
    path = args.file.resolve()
    if not path.is_file():
        print(f"bench_clip_library: {path}: no such file", file=sys.stderr)
        return 1

    import bpy

    import addon
    from addon.core.bvh import read_bvh
    from addon.core.clip import clip_from_bvh

    addon.register()
    reset = lambda: bpy.ops.wm.read_factory_settings(use_empty=True)  # noqa: E731
    reset()
    clip = clip_from_bvh(read_bvh(path))
    scale = clip.unit_scale

    def blender_import():
        with quiet():
            bpy.ops.import_anim.bvh(filepath=str(path), global_scale=scale, rotate_mode='QUATERNION', frame_start=1)

    def courtside_import():
        bpy.ops.courtside.import_clips(files=[{"name": str(path)}], directory="", write_sidecars=False)

    core_s = median_seconds(lambda: clip_from_bvh(read_bvh(path)), args.runs)
    # io_anim_bvh takes ~1.5 s a run: fewer runs, no warm-up.
    blender_s = median_seconds(blender_import, max(3, args.runs // 2), setup=reset, warmup=0)
    with quiet():
        ours_s = median_seconds(courtside_import, args.runs, setup=reset)

    # Same pose: both armatures in one scene, every frame. Our clip drops the T-pose frame.
    reset()
    blender_import()
    theirs = bpy.context.object
    with quiet():
        courtside_import()
    entry = bpy.context.scene.courtside.clips[0]
    shift = 1 if entry.tpose_frame == 0 else 0
    frames = range(1, entry.frames + 1)
    ours_pos = world_positions(bpy, entry.armature, clip.skeleton.names, frames)
    theirs_pos = world_positions(bpy, theirs, clip.skeleton.names, [f + shift for f in frames])
    max_mm = float(np.abs(ours_pos - theirs_pos).max()) * 1000

    print(f"file: {path.name}  {clip.frames} frames, {len(clip.skeleton)} joints  (median of {args.runs} runs)")
    print(f"(a) core read_bvh + clip_from_bvh   {core_s * 1000:9.1f} ms")
    print(f"    io_anim_bvh import              {blender_s * 1000:9.1f} ms")
    print(f"    ratio                           {blender_s / core_s:9.1f} x   (target >= 10x)")
    print(f"(b) courtside.import_clips          {ours_s * 1000:9.1f} ms   (read + T-pose + armature + Action)")
    print(f"    io_anim_bvh import              {blender_s * 1000:9.1f} ms")
    print(f"    ratio                           {blender_s / ours_s:9.1f} x   (target >= 3x)")
    print(f"    same pose at all {entry.frames} frames: max world difference {max_mm:.4f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
