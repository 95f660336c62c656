"""Baking 1,800 frames of a 26-bone character: Courtside's `bake_take` against Blender's `bpy.ops.nla.bake`.

The motion: CMU clips (06_01, 06_02, ... at their 120 fps) joined end to end and cut at 1,800
frames, on the CMU skeleton less five joints (both thumbs, both index fingers, Neck1: 31 -> 26 bones;
the kept joints' local rotations and translations recomputed from the world pose, so the 26-bone
character moves exactly like the 31-bone one). An armature is made for exactly these 26 bones with
`convert.new_armature`.

 1. ours: `bake.bake_take(scene, armature, take, frame_start=1)` (pose basis in numpy, keys with
    foreach_set, Action + NLA strip), warm, the best of several re-bakes (that replace the keys);
 2. Blender: the same motion playing from that Action (active, NLA off), baked by
    `bpy.ops.nla.bake(frame_start=1, frame_end=1800, bake_types={'POSE'}, visual_keying=True,
    only_selected=False, channel_types={'LOCATION', 'ROTATION'})` into a new Action, in the same run;
 3. the keys of both Actions compared on every F-curve they share (same data path and index), at every
    frame; quaternions up to sign (q and -q are one rotation; nla.bake starts on its own hemisphere).

Both sides warm and best-of: nla.bake runs once untimed first (its first call pays for caches),
then the best of --repeat-blender runs; ours the best of --repeat after a first bake. Keys per second
besides wall time. Idle, then under --load busy-loop processes the benchmark starts itself
(benchmarks/cpu_load.py); the ratio always against nla.bake timed in the same condition.

Run: python benchmarks/bench_bake.py [--frames 1800] [--repeat 5] [--repeat-blender 5] [--load 2]
Prints the numbers; exits 1 when the idle ratio is below 10 or a key differs by more than 1e-5.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import bpy  # noqa: E402

from addon.blender.data import anim, convert  # noqa: E402
from addon.blender.jobs import bake  # noqa: E402
from addon.core.library import load_clip  # noqa: E402
from addon.core.skeleton import Skeleton, forward_kinematics, local_from_world  # noqa: E402
from addon.core.take import Take  # noqa: E402

sys.path.insert(0, str(REPO / "benchmarks"))
from cpu_load import conditions, cpu_load, machine_load  # noqa: E402

CMU = REPO.parent / "shared" / "data" / "cmu"
DROPPED = ("LThumb", "RThumb", "LeftHandIndex1", "RightHandIndex1", "Neck1")


def joined_clip_frames(frames: int):
    """(skeleton, rotations, translations) of CMU clips joined until `frames` frames (one skeleton)."""
    rotations, translations, skeleton = [], [], None
    total = 0
    for path in sorted(CMU.glob("06_*.bvh")):
        clip = load_clip(path)
        if skeleton is None:
            skeleton = clip.skeleton
        elif clip.skeleton.names != skeleton.names:
            continue
        rotations.append(clip.rotations)
        translations.append(clip.translations)
        total += clip.frames
        if total >= frames:
            break
    if total < frames:
        raise SystemExit(f"only {total} frames of CMU clips in {CMU}; need {frames}")
    return skeleton, np.concatenate(rotations)[:frames], np.concatenate(translations)[:frames]


def without_joints(skeleton: Skeleton, rotations, translations, dropped) -> tuple[Skeleton, np.ndarray, np.ndarray]:
    """The skeleton and motion without the `dropped` joints, moving the same (world pose recomputed)."""
    keep = [j for j, n in enumerate(skeleton.names) if n not in dropped]
    index = {j: k for k, j in enumerate(keep)}
    parents = []
    for j in keep:
        p = int(skeleton.parents[j])
        while p >= 0 and p not in index:
            p = int(skeleton.parents[p])
        parents.append(index[p] if p >= 0 else -1)
    rest = skeleton.rest_positions()[keep]
    parents_a = np.array(parents)
    offsets = rest - np.where(parents_a[:, None] >= 0, rest[np.maximum(parents_a, 0)], 0.0)
    small = Skeleton([skeleton.names[j] for j in keep], parents, offsets, skeleton.tails[keep])
    g_rot, g_pos = forward_kinematics(skeleton.parents, rotations, translations)
    local_r, local_t = local_from_world(small.parents, g_rot[:, keep], g_pos[:, keep])
    return small, local_r, local_t


def curve_keys(action) -> dict:
    out = {}
    for fcurve in anim.channelbag(action, create=True).fcurves:
        co = np.empty(2 * len(fcurve.keyframe_points), dtype=np.float32)
        fcurve.keyframe_points.foreach_get("co", co)
        out[(fcurve.data_path, fcurve.array_index)] = (co[0::2].astype(np.float64), co[1::2].astype(np.float64))
    return out


def max_key_difference(ours: dict, theirs: dict) -> tuple[float, int, str]:
    """(max difference, F-curves compared, worst curve, nla.bake's worst quaternion norm error):
    quaternion groups compared as unit quaternions up to sign."""
    worst, where, compared = 0.0, "", 0
    norms = []
    paths = sorted({p for p, _ in ours} & {p for p, _ in theirs})
    for path in paths:
        width = 4 if path.endswith("rotation_quaternion") else 3
        indices = [i for i in range(width) if (path, i) in ours and (path, i) in theirs]
        if not indices:
            continue
        frames = ours[(path, indices[0])][0]
        a = np.stack([ours[(path, i)][1] for i in indices], axis=1)
        b = np.stack([np.interp(frames, *theirs[(path, i)]) for i in indices], axis=1)
        if width == 4 and len(indices) == 4:
            # Blender plays a quaternion channel normalised; nla.bake's keys come off unit length by up
            # to ~4e-5 (its matrix-to-quaternion conversion), so both sides are compared as rotations.
            a = a / np.linalg.norm(a, axis=1, keepdims=True)
            b = b / np.linalg.norm(b, axis=1, keepdims=True)
            b = b * np.where((a * b).sum(axis=1, keepdims=True) < 0, -1.0, 1.0)
            norms.append(float(np.abs(np.linalg.norm(np.stack([theirs[(path, i)][1] for i in indices], axis=1),
                                                     axis=1) - 1.0).max()))
        diff = float(np.abs(a - b).max())
        compared += len(indices)
        if diff > worst:
            worst, where = diff, path
    return worst, compared, where, max(norms, default=0.0)


def best_of(fn, repeat: int) -> tuple[float, float]:
    """(best, first) seconds of `repeat` calls of `fn`."""
    times = []
    for _ in range(max(repeat, 1)):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return min(times), times[0]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1800)
    parser.add_argument("--repeat", type=int, default=5, help="timed runs of our bake (the best is reported)")
    parser.add_argument("--repeat-blender", type=int, default=5,
                        help="timed runs of nla.bake after one untimed warm-up run (the best is reported)")
    parser.add_argument("--load", type=int, default=2, help="busy-loop processes for the second run (0: idle only)")
    args = parser.parse_args(argv)

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    skeleton, rotations, translations = joined_clip_frames(args.frames)
    small, rotations, translations = without_joints(skeleton, rotations, translations, DROPPED)
    take = Take(name="bench", skeleton=small, rotations=rotations, translations=translations, fps=120.0).validate()
    armature = convert.new_armature(bpy.context, small, "Bench Rig")
    print(f"take: {take.frames} frames, {len(small)} bones ({', '.join(DROPPED)} dropped from the CMU skeleton); "
          f"Blender {bpy.app.version_string}")

    result = bake.bake_take(scene, armature, take, frame_start=1, ball=False)
    ours_keys = curve_keys(result.action)
    # Blender's bake of the same motion, playing from our Action.
    anim.assign_action(armature, result.action)
    armature.animation_data.use_nla = False
    bpy.context.view_layer.objects.active = armature
    armature.select_set(True)
    override = dict(active_object=armature, object=armature, selected_objects=[armature],
                    selected_editable_objects=[armature])
    baked = []

    def nla_bake():
        before = set(bpy.data.actions)
        with bpy.context.temp_override(**override):
            status = bpy.ops.nla.bake(frame_start=1, frame_end=take.frames, step=1, only_selected=False,
                                      visual_keying=True, bake_types={'POSE'}, channel_types={'LOCATION', 'ROTATION'},
                                      use_current_action=False, clean_curves=False)
        if status != {'FINISHED'}:
            raise SystemExit(f"nla.bake returned {status}")
        new = [act for act in bpy.data.actions if act not in before]
        if not new:
            raise SystemExit("nla.bake made no Action")
        baked.append(new[0])
        anim.assign_action(armature, result.action)  # every run bakes the same motion
        armature.animation_data.use_nla = False

    def ours():
        nonlocal result
        result = bake.bake_take(scene, armature, take, frame_start=1, ball=False)

    nla_bake()  # warm-up, untimed: Blender's first bake pays for caches and Python imports
    theirs = curve_keys(baked[0])
    diff, compared, where, norm_error = max_key_difference(ours_keys, theirs)
    their_keys = sum(len(v[0]) for v in theirs.values())
    print(f"keys: ours {result.keys} in {result.fcurves} F-curves, nla.bake {their_keys} in {len(theirs)} F-curves; "
          f"max key difference {diff:.2e} over {compared} matching F-curves (worst: {where or '-'}; target <= 1e-5); "
          f"nla.bake's quaternion keys off unit length by up to {norm_error:.1e} (compared normalised)")
    rows = {}
    for cond, processes in conditions(args.load):
        with cpu_load(processes):
            print(f"\n== {cond}{f' ({processes} busy-loop processes started by this benchmark)' if processes else ''}; "
                  f"{machine_load()}")
            # Both warm (ours was run above; nla.bake too), both best-of, one after the other.
            ours_s, ours_first = best_of(ours, args.repeat)
            started = time.perf_counter()
            reduced = bake.bake_take(scene, armature, take, frame_start=1, ball=False, reduce_error=1e-4)
            reduced_s = time.perf_counter() - started
            ours()  # back to every frame: nla.bake plays this Action
            anim.assign_action(armature, result.action)
            armature.animation_data.use_nla = False
            blender_s, blender_first = best_of(nla_bake, args.repeat_blender)
            rows[cond] = (ours_s, blender_s)
            print(f"ours: bake_take {ours_s * 1e3:.1f} ms (best of {args.repeat}, warm; first {ours_first * 1e3:.1f} ms), "
                  f"{result.keys / ours_s / 1e6:.2f} M keys/s; reduced (1e-4): {reduced_s * 1e3:.1f} ms, "
                  f"{reduced.keys} of {reduced.keys_before_reduction} keys")
            print(f"blender: nla.bake {blender_s * 1e3:.1f} ms (best of {args.repeat_blender} after a warm-up run; "
                  f"first timed {blender_first * 1e3:.1f} ms), {their_keys / blender_s / 1e6:.2f} M keys/s")
            print(f"ratio: {blender_s / ours_s:.1f}x faster (target >= 10x); keys per second "
                  f"{(result.keys / ours_s) / (their_keys / blender_s):.1f}x")
    for action in baked:
        bpy.data.actions.remove(action)
    ratio = rows["idle"][1] / rows["idle"][0]
    print("\n" + "; ".join(f"{c}: {o * 1e3:.1f} ms vs {b * 1e3:.1f} ms = {b / o:.1f}x" for c, (o, b) in rows.items()))
    return 0 if ratio >= 10.0 and diff <= 1e-5 and compared > 0 else 1


if __name__ == "__main__":
    sys.exit(main())
