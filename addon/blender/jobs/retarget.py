"""Retargeting in Blender: a take read from one armature, moved onto another by `core.retarget`, baked
there through `jobs.bake` (an Action and a strip of its Courtside NLA track; the target's bone rolls
and rest are `core.bonespace`'s, inside the bake).

The take is read by the caller (`data.takes.take_from_armature`: the source armature's active Action,
else its last Courtside strip); the target's rest Skeleton comes from `data.armature`. Everything is
computed before any Blender data changes, so a refused target (no legs, a map with empty chains,
other units) keeps its Action and NLA as they were.

A generated Rigify rig (`core.retarget_map.rigify_controls`) is posed through its controls: the take is
retargeted onto its ORG bones (the metarig's body), turned into keys on the FK controls that drive them
(`core.retarget.control_take`), and the strip also keys the limbs' IK/FK switches to FK and the neck and
head to follow the chest (`RIGIFY_*_SWITCHES`); its DEF bones then follow through Rigify's constraints.
"""
from __future__ import annotations

import numpy as np

from ...core.bonespace import skeleton_from_rest
from ...core.errors import CourtsideError
from ...core.retarget import Retargeted, control_take, retarget, with_root_motion
from ...core.retarget_map import BoneMap, RigifyControls, auto_map, is_generated_rigify, rigify_controls
from ...core.skeleton import Skeleton
from ...core.take import Take
from ..data import anim
from ..data.armature import armature_skeleton, bone_order
from .bake import BakeResult, bake_take


def target_skeleton(armature) -> Skeleton:
    """Every bone of the armature, parents first, as a Skeleton (world orientation and scale)."""
    if armature is None or armature.type != 'ARMATURE':
        raise CourtsideError(f"'{getattr(armature, 'name', armature)}' is not an armature")
    bones = armature.data.bones
    return armature_skeleton(armature, [bones[i].name for i in bone_order(bones)])


def automatic_map(armature) -> BoneMap:
    """The bone map from the names; on a generated Rigify rig, its FK controls."""
    return auto_map(target_skeleton(armature), name=armature.name)


def is_rigify_rig(armature) -> bool:
    return armature is not None and armature.type == 'ARMATURE' and is_generated_rigify(armature.data.bones.keys())


def proxy_skeleton(armature, rig: RigifyControls) -> Skeleton:
    """The ORG bones that the retarget poses, in their anatomical hierarchy, from the rig's rest."""
    bones = armature.data.bones
    names = rig.proxy_names
    heads = np.array([bones[n].head_local for n in names], dtype=np.float64)
    tails = np.array([bones[n].tail_local for n in names], dtype=np.float64)
    leaves = [j not in rig.proxy_parents for j in range(len(names))]
    return skeleton_from_rest(names, rig.proxy_parents, heads, tails, leaves, np.array(armature.matrix_world))


def _copied(bone, keyed) -> str | None:
    """The keyed control whose whole world transform the pose bone copies (a Copy Transforms at full
    influence, world to world), else None."""
    for c in bone.constraints:
        if (c.type == 'COPY_TRANSFORMS' and not c.mute and c.influence >= 1.0 - 1e-6 and c.subtarget in keyed
                and c.owner_space == 'WORLD' and c.target_space == 'WORLD'):
            return c.subtarget
    return None


def followed_controls(armature, names) -> list[str | None]:
    """Per control, the control whose pose it follows: up its parents, the first keyed control, or the
    one a bone on the way copies (Rigify's upper_arm_fk.L hangs from ORG-shoulder.L, which copies
    shoulder.L); None: none."""
    keyed, pose = set(names), armature.pose.bones
    out = []
    for n in names:
        bone, found = pose[n].parent, None
        while bone is not None and found is None:
            found = bone.name if bone.name in keyed else _copied(bone, keyed)
            bone = bone.parent
        out.append(found)
    return out


def _ordered(armature, names) -> list[str]:
    """`names` with each after its Blender parent among them and after the control it follows."""
    bones = armature.data.bones
    order = [bones[i].name for i in bone_order(bones) if bones[i].name in set(names)]
    followed = dict(zip(names, followed_controls(armature, names)))
    nearest = {}
    for n in names:
        parent = bones[n].parent
        while parent is not None and parent.name not in followed:
            parent = parent.parent
        nearest[n] = parent.name if parent is not None else None
    done, out = set(), []

    def visit(n, path=()):
        if n in done or n is None:
            return
        if n in path:
            raise CourtsideError(f"the Rigify controls follow each other in a loop at '{n}'")
        for first in (nearest[n], followed[n]):
            visit(first, path + (n,))
        done.add(n)
        out.append(n)

    for n in order:
        visit(n)
    return out


def _check_switches(armature, rig: RigifyControls) -> None:
    missing = [f'{bone}["{prop}"]' for bone, prop, _ in rig.switches
               if armature.pose.bones.get(bone) is None or prop not in armature.pose.bones[bone]]
    if missing:
        raise CourtsideError(f"the Rigify rig '{armature.name}' lacks the switches {', '.join(missing)} (a rig "
                             "generated from another metarig, or an older Rigify): it cannot be put in FK")


def _key_switches(armature, rig: RigifyControls, baked: BakeResult) -> None:
    """The switches, held over the strip (CONSTANT keys at its ends), in the baked Action."""
    container = anim.channelbag(baked.action, create=True)
    frames = np.array([baked.frame_start, max(baked.frame_end, baked.frame_start + 1)], dtype=np.float32)
    for bone, prop, value in rig.switches:
        fcurve = anim.new_fcurve(container, f'pose.bones["{bone}"]["{prop}"]', 0, bone)
        anim.write_step_keys(fcurve, frames, np.full(2, value, dtype=np.float32))


def retarget_onto_rigify(scene, take: Take, target, bone_map: BoneMap | None = None, *, ik: bool = True,
                         name: str | None = None, **bake_options) -> tuple[Retargeted, BakeResult]:
    """`take` onto a generated Rigify rig: retargeted onto its ORG bones, baked onto its FK controls
    (the Retarget panel's rows name controls: `rigify_controls`), the switches keyed on the strip. Returns
    the retarget on the ORG bones and the bake."""
    rig = rigify_controls(target.data.bones.keys(), bone_map, name=target.name)
    _check_switches(target, rig)
    result = retarget(take, proxy_skeleton(target, rig), rig.proxy, foot_ik=ik, hand_ik=ik)
    names = _ordered(target, rig.keyed)
    controls = armature_skeleton(target, names)
    followed = followed_controls(target, names)
    keys = control_take(result.take, controls, [names.index(f) if f else -1 for f in followed], rig)
    baked = bake_take(scene, target, keys, name=name or f"{take.name}_retarget", **bake_options)
    _key_switches(target, rig, baked)
    return result, baked


def retarget_onto(scene, take: Take, target, bone_map: BoneMap | None = None, *, ik: bool = True,
                  name: str | None = None, **bake_options) -> tuple[Retargeted, BakeResult]:
    """Retarget `take` onto the armature `target` and bake it there (bake_take's options); hips under a
    root bone the map leaves out hand the ground projection of their motion to it (root motion,
    `core.retarget.with_root_motion`: the root on the floor under the hips, turned with the body's
    facing). A generated Rigify rig is baked onto its FK controls (`retarget_onto_rigify`)."""
    if is_rigify_rig(target):
        return retarget_onto_rigify(scene, take, target, bone_map, ik=ik, name=name, **bake_options)
    result = retarget(take, target_skeleton(target), bone_map, foot_ik=ik, hand_ik=ik)
    baked = bake_take(scene, target, with_root_motion(result.take, result.target_map),
                      name=name or f"{take.name}_retarget", **bake_options)
    return result, baked


__all__ = ["automatic_map", "followed_controls", "is_rigify_rig", "proxy_skeleton", "retarget_onto",
           "retarget_onto_rigify", "target_skeleton"]
