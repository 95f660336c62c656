"""Retargeting in Blender: a take read from one armature, moved onto another by `core.retarget`, baked
there through `jobs.bake` (an Action and a strip of its Courtside NLA track; the target's bone rolls
and rest are `core.bonespace`'s, inside the bake).

The take is read by the caller (`data.takes.take_from_armature`: the source armature's active Action,
else its last Courtside strip); the target's rest Skeleton comes from `data.armature`. Everything is
computed before any Blender data changes, so a refused target (no legs, a map with empty chains,
other units) keeps its Action and NLA as they were.
"""
from __future__ import annotations

from ...core.errors import CourtsideError
from ...core.retarget import Retargeted, retarget, with_root_motion
from ...core.retarget_map import BoneMap, auto_map
from ...core.skeleton import Skeleton
from ...core.take import Take
from ..data.armature import armature_skeleton, bone_order
from .bake import BakeResult, bake_take


def target_skeleton(armature) -> Skeleton:
    """Every bone of the armature, parents first, as a Skeleton (world orientation and scale)."""
    if armature is None or armature.type != 'ARMATURE':
        raise CourtsideError(f"'{getattr(armature, 'name', armature)}' is not an armature")
    bones = armature.data.bones
    return armature_skeleton(armature, [bones[i].name for i in bone_order(bones)])


def automatic_map(armature) -> BoneMap:
    return auto_map(target_skeleton(armature), name=armature.name)


def retarget_onto(scene, take: Take, target, bone_map: BoneMap | None = None, *, ik: bool = True,
                  name: str | None = None, **bake_options) -> tuple[Retargeted, BakeResult]:
    """Retarget `take` onto the armature `target` and bake it there (bake_take's options); hips under a
    still root bone hand their motion to it (root motion, `core.retarget.with_root_motion`)."""
    result = retarget(take, target_skeleton(target), bone_map, foot_ik=ik, hand_ik=ik)
    baked = bake_take(scene, target, with_root_motion(result.take), name=name or f"{take.name}_retarget",
                      **bake_options)
    return result, baked


__all__ = ["automatic_map", "retarget_onto", "target_skeleton"]
