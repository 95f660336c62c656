"""`courtside retarget --take FILE.bvh|FILE.usd --target RIG.bvh|RIG.blend|RIG.fbx --out FILE.bvh|FILE.usda`.

The take is read in core (a BVH: its ball joint is the ball, contacts measured from the motion; a
Courtside USD export: the SkelAnimation, its `courtside:` contact curves and the ball), the target
rig's rest skeleton from a BVH in core or from an armature in a .blend / .fbx through the bpy
module. `core.retarget` moves the take onto it; the result is written as BVH (the ball as the
position-only `Ball` root, like `courtside synthesize`) or UsdSkel. A rig whose hips hang under a root
bone (Unreal's `root`) gets root motion (`core.retarget.with_root_motion`: the root on the floor under
the hips, turned with the body's facing; in the BVH the hips then carry position channels too). A rig
that is not a humanoid, a bone map that leaves required chains empty, or a rig in other units is an
error naming what is missing, and nothing is written.
"""
from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from addon.core.atomic import write_atomic
from addon.core.bvh import format_bvh, read_bvh
from addon.core.clip import clip_from_bvh
from addon.core.errors import CourtsideError
from addon.core.library import load_clip, prepare_clip
from addon.core.retarget import retarget, with_root_motion
from addon.core.retarget_map import read_bone_map
from addon.core.skeleton import Skeleton
from addon.core.take import Take, measured_take

from .synthesize import BALL_JOINT, _z_up_to_y_up, euler_zyx_degrees

NAME = "retarget"
HELP = "Move a take (BVH or Courtside USD) onto another humanoid rig (BVH, .blend or .fbx armature)"
TAKE_SUFFIXES = (".bvh", ".usd", ".usda", ".usdc")
TARGET_SUFFIXES = (".bvh", ".blend", ".fbx")
OUT_SUFFIXES = (".bvh", ".usd", ".usda", ".usdc", ".blend")


def add_arguments(parser):
    parser.add_argument("--take", required=True, metavar="FILE", help="the take: a .bvh or a Courtside .usd export")
    parser.add_argument("--target", required=True, metavar="RIG", help="the rig: a .bvh, or a .blend / .fbx armature")
    parser.add_argument("--out", required=True, metavar="FILE", help="where to write: .bvh, .usda / .usdc, or .blend "
                        "(a .blend / .fbx target with the take baked onto its armature: an Action and an NLA strip)")
    parser.add_argument("--armature", metavar="NAME", help="the armature object in a .blend / .fbx with several")
    parser.add_argument("--map", metavar="PRESET.json", help="a bone map preset for the target (default: automatic)")
    parser.add_argument("--variant", metavar="NAME", help="the take's variant in a USD file with several")
    parser.add_argument("--no-ik", action="store_true", help="no foot or hand IK after the rotation transfer")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors")


def _fail(message: str, code: int = 1) -> int:
    print(f"courtside retarget: {message}", file=sys.stderr)
    return code


def run(args) -> int:
    from ..blender_session import leave

    return leave(_run(args))  # (leave: Blender's exit handler, once a .blend / .fbx rig started it)


def _run(args) -> int:
    take_path, target_path, out = Path(args.take), Path(args.target), Path(args.out)
    for path, suffixes, what in ((take_path, TAKE_SUFFIXES, "--take"), (target_path, TARGET_SUFFIXES, "--target"),
                                 (out, OUT_SUFFIXES, "--out")):
        if path.suffix.lower() not in suffixes:
            return _fail(f"{what} must be one of {', '.join(suffixes)}: {path}", 2)
    if out.exists() and not args.overwrite:
        return _fail(f"{out} exists (--overwrite to replace it)", 2)
    if out.suffix.lower() == ".blend" and target_path.suffix.lower() == ".bvh":
        return _fail("--out .blend bakes onto the target's armature: give a .blend or .fbx --target", 2)
    try:
        take = read_take(take_path, args.variant)
        target = read_target(target_path, args.armature)
        bone_map = read_bone_map(args.map) if args.map else None
        if out.suffix.lower() == ".blend":
            return _bake_into_blend(args, take, target_path, bone_map, out)
        result = retarget(take, target, bone_map, foot_ik=not args.no_ik, hand_ik=not args.no_ik)
        moved = with_root_motion(result.take, result.target_map)
        if out.suffix.lower() == ".bvh":
            write_take_bvh(out, moved)
        else:
            from addon.exporters.usd_skel import write_usd

            write_usd(out, [moved], overwrite=args.overwrite)
    except CourtsideError as exc:
        return _fail(str(exc))
    if not args.quiet:
        print(f"{out}: {result.take.frames} frames on {len(target)} joints ({target_path.name}), "
              f"leg ratio {result.leg_ratio:.3f}")
        planted = np.isfinite(result.foot_goals[..., 0]).sum()
        held = np.isfinite(result.palm_goals[..., 0]).sum()
        print(f"  {planted} planted foot frames pinned, {held} hand frames holding the ball")
    return 0


def _bake_into_blend(args, take: Take, target_path: Path, bone_map, out: Path) -> int:
    """The take baked onto the armature `read_target` left in Blender (an Action and a Courtside NLA
    strip, jobs.retarget), saved as `out`."""
    import bpy

    from addon.blender.jobs.retarget import retarget_onto

    from ..blender_session import ensure_registered, save_blend

    ensure_registered()
    armature = bpy.data.objects[_picked_armature(target_path, args.armature)]
    result, baked = retarget_onto(bpy.context.scene, take, armature, bone_map, ik=not args.no_ik)
    save_blend(out)
    if not args.quiet:
        print(f"{out}: '{take.name}' baked onto '{armature.name}' as '{baked.action.name}' (frames "
              f"{baked.frame_start}-{baked.frame_end:g}), leg ratio {result.leg_ratio:.3f}")
    return 0


def write_take_bvh(path: Path, take: Take) -> None:
    """A take as BVH (Y up, metres; `courtside synthesize`'s layout, the ball as the position-only root
    `Ball`): position channels on the roots and on every joint whose translation moves (the hips under a
    root that carries root motion), rotation channels on all."""
    skeleton = take.skeleton
    names, parents = list(skeleton.names), [int(p) for p in skeleton.parents]
    moving = np.abs(take.translations - skeleton.offsets).max(axis=(0, 2)) > 1e-9
    rot = euler_zyx_degrees(_z_up_to_y_up(take.rotations, quaternion=True))
    channels, columns = [], []
    for j, p in enumerate(parents):
        if p < 0 or moving[j]:
            channels.append(["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"])
            columns += [_z_up_to_y_up(take.translations[:, j]), rot[:, j]]
        else:
            channels.append(["Zrotation", "Yrotation", "Xrotation"])
            columns.append(rot[:, j])
    offsets, tails = _z_up_to_y_up(skeleton.offsets), _z_up_to_y_up(skeleton.tails)
    if take.ball is not None:
        if BALL_JOINT in names:
            raise CourtsideError(f"the skeleton already has a joint named '{BALL_JOINT}'")
        names.append(BALL_JOINT)
        parents.append(-1)
        offsets, tails = np.vstack([offsets, np.zeros(3)]), np.vstack([tails, [0.0, 0.24, 0.0]])
        channels.append(["Xposition", "Yposition", "Zposition"])
        columns.append(_z_up_to_y_up(take.ball))
    text = format_bvh(names, parents, offsets, channels, np.concatenate(columns, axis=1), 1.0 / take.fps, tails)
    write_atomic(path, lambda f: f.write(text.encode("utf-8")))


# -- reading ------------------------------------------------------------------------------------------

def read_take(path: Path, variant: str | None = None) -> Take:
    if path.suffix.lower() == ".bvh":
        return _bvh_take(path)
    return _usd_take(path, variant)


def _bvh_take(path: Path) -> Take:
    """A BVH as a take: its ball joint (if any) is the ball, the contacts are measured on the motion."""
    return replace(measured_take(load_clip(path)), name=path.stem)


def _usd_take(path: Path, variant: str | None) -> Take:
    """A Courtside UsdSkel export as a take (`addon.exporters.usd_skel.read_usd_take`), named after the file."""
    from addon.exporters.usd_skel import read_usd_take

    return replace(read_usd_take(path, variant), name=path.stem)


def read_target(path: Path, armature: str | None = None) -> Skeleton:
    if path.suffix.lower() == ".bvh":
        # In metres whatever the file's unit; a ball joint (a take used as the rig) is not the body.
        return prepare_clip(clip_from_bvh(read_bvh(path)), remove_tpose=False).skeleton
    return _armature_skeleton(path, armature)


def _armature_skeleton(path: Path, armature: str | None) -> Skeleton:
    """The rest Skeleton of an armature in a .blend or .fbx (Blender's own reader)."""
    if not path.is_file():
        raise CourtsideError("no such file", path)
    from ..blender_session import quiet, report_text

    import bpy

    from addon.blender.data.armature import armature_skeleton, bone_order

    try:
        with quiet():
            if path.suffix.lower() == ".blend":
                bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False)
            else:
                bpy.ops.wm.read_factory_settings(use_empty=True)
                bpy.ops.import_scene.fbx(filepath=str(path))
    except RuntimeError as exc:
        raise CourtsideError(f"Blender cannot read the file ({report_text(exc)})", path) from None
    obj = bpy.data.objects[_picked_armature(path, armature)]
    bones = obj.data.bones
    return armature_skeleton(obj, [bones[i].name for i in bone_order(bones)])


def _picked_armature(path: Path, armature: str | None) -> str:
    """The name of the armature to use in the file Blender has open: `armature`, or the only one."""
    import bpy

    rigs = [o.name for o in bpy.data.objects if o.type == "ARMATURE"]
    if armature is not None:
        if armature not in rigs:
            raise CourtsideError(f"no armature named '{armature}'", path)
        return armature
    if len(rigs) != 1:
        raise CourtsideError(f"pick the armature with --armature (armatures: {', '.join(rigs) or 'none'})", path)
    return rigs[0]
