"""Retargeting the showcase performance onto the test rigs (tests/retarget_rigs.py: Mixamo-named with
A-pose arms, Unreal-named with 5 spine + 2 neck bones and longer legs, Blender-named 1.2 times larger,
3ds Max Biped-named with 1 spine + 1 neck bone), Rigify's human metarig and the rig Rigify generates from
it (through the bpy module; baked onto its FK controls, measured on its DEF bones as Blender evaluates
them), measured per rig:

- limb bone directions against the source (upper arm, forearm, upper leg, lower leg; degrees, median and
  max over bones and frames), after the rotation transfer alone and after the IK; the feet apart: their
  bone directions (ankle to toe joint, which differ where the rest feet have other shapes) and the tilt of
  their soles (the floor's normal turned as each foot turned from its rest) against the source's;
- foot skating (core.runtime.metrics.foot_skating on the toe tips) of the target, also scaled back to the
  source's size, and of the source;
- planted foot ends' (toe tips') distance to the contact positions they were pinned to (median, max, cm);
- held ball: the ball's distance from where it sat on the source's palm, on the target's palm (median,
  max, cm; two-handed holds included), and how far the arm IK fell short of that (max, frames > 1 cm);
- hips height (at the top of the legs) over the floor / source's, against the leg length ratio;
- the time to retarget the take;
- root motion on the Unreal-named rig (core.retarget.with_root_motion, for several yaw smoothings): the
  body's world pose against the retarget's, the root's height and non-yaw rotation, its yaw against the
  body's facing, the yaw's wobble (RMS angular acceleration, turn reversals).

With --blender instead: 1,800 frames onto a 60-bone rig with odd bone rolls, Courtside's route (read,
retarget, bake) against Copy Rotation constraints + nla.bake, times and directions read back.

Run: python benchmarks/bench_retarget.py [--seconds 14] [--json FILE] [--blender]
     python benchmarks/bench_retarget.py --sheets DIR [--rigs source mixamo ... rigify_generated]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
for path in (REPO, REPO / "tests"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

from addon.core import quat  # noqa: E402
from addon.core.bundle import load_bundle  # noqa: E402
from addon.core.control_curves import load_control_preset  # noqa: E402
from addon.core.presets import shipped_folder  # noqa: E402
from addon.core.retarget import ROOT_YAW_SMOOTHING_S, facing_yaw, retarget, with_root_motion  # noqa: E402
from addon.core.runtime.metrics import foot_skating  # noqa: E402
from addon.core.runtime.rig import skeleton_for_bundle  # noqa: E402
from addon.core.synthesis import synthesize  # noqa: E402
from retarget_rigs import TARGETS, enable_rigify  # noqa: E402

LIMBS = [(f"{side}_{a}", f"{side}_{b}") for side in ("left", "right")
         for a, b in (("upper_arm", "forearm"), ("forearm", "hand"), ("upper_leg", "lower_leg"),
                      ("lower_leg", "foot"), ("foot", "toe"))]


LEG_BONES = [k for k, (a, _) in enumerate(LIMBS) if a.split("_", 1)[1] in ("upper_leg", "lower_leg")]
FOOT_BONES = [k for k, (a, _) in enumerate(LIMBS) if a.split("_", 1)[1] == "foot"]
ARM_BONES = [k for k in range(len(LIMBS)) if k not in LEG_BONES + FOOT_BONES]
BODY_BONES = LEG_BONES + ARM_BONES  # the feet keep their sole's turn from rest, not their bone's direction


def _sole_normals(take, bone_map):
    """(F, 2, 3) the feet's sole normals: the floor's normal at rest turned as each foot turned from its rest."""
    rot = take.world()[0]
    joints = [take.skeleton.index(bone_map.chains[f"{s}_foot"][0]) for s in ("left", "right")]
    return quat.rotate(rot[:, joints], np.broadcast_to([0.0, 0.0, 1.0], (take.frames, 2, 3)))


def _directions(before, after, sole_deg):
    """The direction columns: body bones (all limb bones but the feet) before / after the IK, the feet's bone
    directions (the rest poses' foot shapes differ) and the tilt of their soles against the source's."""
    return {"dir_deg_transfer": [float(np.median(before[:, BODY_BONES])), float(before[:, BODY_BONES].max())],
            "dir_deg_after_ik": [float(np.median(after[:, BODY_BONES])), float(after[:, BODY_BONES].max())],
            "dir_deg_after_ik_legs_arms_p95": [float(np.percentile(after[:, LEG_BONES], 95)),
                                               float(np.percentile(after[:, ARM_BONES], 95))],
            "foot_dir_deg": [float(np.median(after[:, FOOT_BONES])), float(after[:, FOOT_BONES].max())],
            "sole_tilt_deg": [float(np.median(sole_deg)), float(sole_deg.max())]}


def _bone_vectors(take, bone_map, pairs=LIMBS):
    pos = take.world()[1]
    index = {c: take.skeleton.index(v[0]) for c, v in bone_map.chains.items() if c not in ("spine", "neck")}
    return np.stack([pos[:, index[b]] - pos[:, index[a]] for a, b in pairs], axis=1)


def _angles(u, v):
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.sum(u * v, axis=-1)))


def _toes(take, bone_map):
    """(F, 2, 3) the toe tips (the toe joints' End Sites), where the contacts are measured."""
    rot, pos = take.world()
    joints = [take.skeleton.index(bone_map.chains[f"{s}_toe"][0]) for s in ("left", "right")]
    return np.stack([pos[:, j] + quat.rotate(rot[:, j], take.skeleton.tails[j]) for j in joints], axis=1)


def measure(take, name, target) -> dict:
    start = time.perf_counter()
    out = retarget(take, target)
    seconds = time.perf_counter() - start
    plain = retarget(take, target, foot_ik=False, hand_ik=False)
    src_vec = _bone_vectors(take, out.source_map)
    before = _angles(src_vec, _bone_vectors(plain.take, plain.target_map))
    after = _angles(src_vec, _bone_vectors(out.take, out.target_map))
    pos = out.take.world()[1]
    planted = np.isfinite(out.foot_goals[..., 0])
    pin = np.linalg.norm(_toes(out.take, out.target_map)[planted] - out.foot_goals[planted], axis=-1) * 100
    held = np.isfinite(out.palm_goals[..., 0])
    reach = np.linalg.norm(out.palms[held] - out.palm_goals[held], axis=-1) * 100
    ball = np.broadcast_to(out.take.ball[:, None], out.palms.shape)
    palm = np.linalg.norm(ball - out.palms - out.ball_offsets, axis=-1)[held] * 100
    # The hips' height at the top of the legs (the upper legs' midpoint), as core.retarget scales it.
    legs = [f"{s}_upper_leg" for s in ("left", "right")]
    hips_s = take.world()[1][:, [take.skeleton.index(out.source_map.chains[c][0]) for c in legs], 2].mean(axis=1)
    hips_t = pos[:, [target.index(out.target_map.chains[c][0]) for c in legs], 2].mean(axis=1)
    return {"rig": name, "joints": len(target), "spine_neck": f"{len(out.target_map.bones('spine'))}+"
            f"{len(out.target_map.bones('neck'))}", "leg_ratio": out.leg_ratio,
            "hips_height_ratio": float(np.mean(hips_t / hips_s)),
            **_directions(before, after, _angles(_sole_normals(take, out.source_map),
                                                 _sole_normals(out.take, out.target_map))),
            "skating_target": foot_skating(_toes(out.take, out.target_map), take.fps),
            # ... and in the source's size: positions / leg ratio (heights and speeds scale with the body)
            "skating_target_normalised": foot_skating(_toes(out.take, out.target_map) / out.leg_ratio, take.fps),
            "skating_source": foot_skating(_toes(take, out.source_map), take.fps),
            "pin_cm": [float(np.median(pin)), float(pin.max())], "pinned_frames": int(planted.sum()),
            "palm_cm": [float(np.median(palm)), float(palm.max())], "held_frames": int(held.sum()),
            "reach_cm": [float(np.median(reach)), float(reach.max())],
            "reach_short_frames": int((reach > 1.0).sum()),
            "ms": seconds * 1e3}


def root_motion(take, smoothings=(0.0, 0.1, ROOT_YAW_SMOOTHING_S, 0.4)) -> list[dict]:
    """Root motion on the Unreal-named rig, one row per yaw smoothing (seconds; the default marked)."""
    out = retarget(take, TARGETS["unreal"]())
    skeleton, fps = out.take.skeleton, take.fps
    root = skeleton.index("root")
    body = [j for j in range(len(skeleton)) if j != root]
    w_in, p_in = out.take.world()
    facing = facing_yaw(out.take, out.target_map)
    rows = []
    for sigma in smoothings:
        start = time.perf_counter()
        moved = with_root_motion(out.take, out.target_map, yaw_smoothing_s=sigma)
        seconds = time.perf_counter() - start
        w, p = moved.world()
        q = moved.rotations[:, root]
        yaw = np.unwrap(2.0 * np.arctan2(q[:, 3], q[:, 0]))
        off = np.degrees(np.abs(yaw - facing))
        turning = np.diff(yaw)
        rows.append({"smoothing_s": sigma, "default": sigma == ROOT_YAW_SMOOTHING_S,
                     "body_world_m": float(np.abs(p[:, body] - p_in[:, body]).max()),
                     "body_rotation": float(np.abs(quat.to_matrix(w[:, body]) - quat.to_matrix(w_in[:, body])).max()),
                     "root_height_m": float(np.abs(moved.translations[:, root, 2]).max()),
                     "root_non_yaw": float(np.abs(q[:, 1:3]).max()),
                     "yaw_off_facing_deg": [float(np.median(off)), float(off.max())],
                     "yaw_accel_rms_deg_s2": float(np.degrees(np.sqrt(np.mean((np.diff(yaw, 2) * fps ** 2) ** 2)))),
                     "turn_reversals_per_10s": float(np.sum(np.diff(np.sign(turning)) != 0) / (len(yaw) / fps) * 10),
                     "ms": seconds * 1e3})
    return rows


def rigify_metarig():
    """Rigify's human metarig (the add-on the bpy wheel ships), its rest as a Skeleton."""
    import bpy

    from addon.blender.jobs.retarget import target_skeleton

    bpy.ops.wm.read_factory_settings(use_empty=True)
    enable_rigify()
    bpy.ops.object.armature_human_metarig_add()
    return target_skeleton(bpy.context.active_object)


def rigify_generated():
    """The rig Rigify generates from its human metarig (in the bpy module: enabled as a default add-on, else
    its register() stops before declaring its rig parameters), the metarig removed; from an empty scene."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    enable_rigify()
    bpy.ops.object.armature_human_metarig_add()
    metarig = bpy.context.active_object
    bpy.ops.pose.rigify_generate()
    rig = bpy.data.objects["rig"]
    bpy.data.objects.remove(metarig)
    bpy.context.view_layer.objects.active = rig
    return rig


DEF_LIMBS = {"upper_arm": "DEF-upper_arm", "forearm": "DEF-forearm", "hand": "DEF-hand", "upper_leg": "DEF-thigh",
             "lower_leg": "DEF-shin", "foot": "DEF-foot", "toe": "DEF-toe"}


def _def_sample(rig, frames):
    """Evaluated DEF limb heads {chain: (F, 3)}, toe tips (F, 2, 3) and palm axes (F, 2, 3) of a Rigify rig."""
    import bpy

    from addon.blender.data.armature import sample_pose

    names = [f"{b}.{s}" for s in "LR" for b in DEF_LIMBS.values()]
    m = sample_pose(bpy.context.scene, rig, names, frames)
    heads = {f"{side}_{part}": m[:, names.index(f"{b}.{s}"), :3, 3] for side, s in (("left", "L"), ("right", "R"))
             for part, b in DEF_LIMBS.items()}
    y = {n: m[:, names.index(n), :3, 1] / np.linalg.norm(m[:, names.index(n), :3, 1], axis=-1, keepdims=True)
         for n in names}
    toes = np.stack([heads[f"{side}_toe"] + y[f"DEF-toe.{s}"] * rig.data.bones[f"DEF-toe.{s}"].length
                     for side, s in (("left", "L"), ("right", "R"))], axis=1)
    hand_axes = np.stack([y[f"DEF-hand.{s}"] for s in "LR"], axis=1)
    # The sole normals: the floor's normal at rest turned as each DEF foot turned from its rest.
    soles = np.stack([m[:, names.index(f"DEF-foot.{s}"), :3, :3] @ np.linalg.inv(
        np.array(rig.data.bones[f"DEF-foot.{s}"].matrix_local)[:3, :3]) @ [0.0, 0.0, 1.0] for s in "LR"], axis=1)
    return heads, toes, hand_axes, soles


def measure_rigify_generated(take) -> dict:
    """The take baked onto a generated Rigify rig's FK controls (jobs.retarget), measured on its DEF bones
    as Blender evaluates them (the rig's constraints, the IK/FK switches the strip keys)."""
    import bpy

    from addon.blender.jobs.retarget import retarget_onto
    from addon.core.retarget_map import auto_map
    from addon.core.runtime.rig import HAND_OFFSET

    rig = rigify_generated()
    scene = bpy.context.scene
    start = time.perf_counter()
    out, baked = retarget_onto(scene, take, rig, frame_start=1)
    seconds = time.perf_counter() - start
    _, plain_baked = retarget_onto(scene, take, rig, ik=False, name="plain", frame_start=take.frames + 10)
    heads, toes, hand_axes, soles = _def_sample(rig, 1 + np.arange(take.frames))
    plain_heads, *_ = _def_sample(rig, take.frames + 10 + np.arange(take.frames))
    src_map = auto_map(take.skeleton)
    src_vec = _bone_vectors(take, src_map)
    def_vec = np.stack([heads[b] - heads[a] for a, b in LIMBS], axis=1)
    before = _angles(src_vec, np.stack([plain_heads[b] - plain_heads[a] for a, b in LIMBS], axis=1))
    after = _angles(src_vec, def_vec)
    # ... and the DEF bones against the core's retarget onto the ORG bones (the control solve's error)
    org_pos = out.take.world()[1]
    org = {c: org_pos[:, out.take.skeleton.index(v[0])] for c, v in out.target_map.chains.items()}
    solve = _angles(np.stack([org[b] - org[a] for a, b in LIMBS], axis=1), def_vec)
    planted = np.isfinite(out.foot_goals[..., 0])
    pin = np.linalg.norm(toes[planted] - out.foot_goals[planted], axis=-1) * 100
    held = np.isfinite(out.palm_goals[..., 0])
    palms = np.stack([heads[f"{side}_hand"] for side in ("left", "right")], axis=1) + \
        out.leg_ratio * HAND_OFFSET * hand_axes
    reach = np.linalg.norm(out.palms[held] - out.palm_goals[held], axis=-1) * 100
    ball = np.broadcast_to(out.take.ball[:, None], palms.shape)
    palm = np.linalg.norm(ball - palms - out.ball_offsets, axis=-1)[held] * 100
    legs = [f"{s}_upper_leg" for s in ("left", "right")]
    hips_s = take.world()[1][:, [take.skeleton.index(src_map.chains[c][0]) for c in legs], 2].mean(axis=1)
    hips_t = np.mean([heads[c][:, 2] for c in legs], axis=0)
    return {"rig": "rigify_generated (DEF, evaluated)", "joints": len(rig.data.bones),
            "spine_neck": f"{len(out.target_map.bones('spine'))}+{len(out.target_map.bones('neck'))}",
            "leg_ratio": out.leg_ratio, "hips_height_ratio": float(np.mean(hips_t / hips_s)),
            **_directions(before, after, _angles(_sole_normals(take, src_map), soles)),
            "dir_deg_def_vs_org": [float(np.median(solve)), float(solve.max())],
            "skating_target": foot_skating(toes, take.fps),
            "skating_target_normalised": foot_skating(toes / out.leg_ratio, take.fps),
            "skating_source": foot_skating(_toes(take, src_map), take.fps),
            "pin_cm": [float(np.median(pin)), float(pin.max())], "pinned_frames": int(planted.sum()),
            "palm_cm": [float(np.median(palm)), float(palm.max())], "held_frames": int(held.sum()),
            "reach_cm": [float(np.median(reach)), float(reach.max())],
            "reach_short_frames": int((reach > 1.0).sum()),
            "ms": seconds * 1e3, "keyed_bones": len({fc.data_path.split('"')[1] for fc in _fcurves(baked.action)
                                                     if fc.data_path.startswith("pose.bones")}),
            "plain_strip": plain_baked.strip.name}


def _fcurves(action):
    from addon.blender.data import anim

    container = anim.channelbag(action)
    return list(container.fcurves) if container is not None else []


def deform_mannequin(rig):
    """A mannequin on a Rigify rig's DEF bones (what a character mesh is bound to), as "<rig> Body" so the
    contact sheet uses it: the DEF bones in their anatomical hierarchy (a DEF bone under ORG-X hangs from
    DEF-X), the face's left out, skinned by core.mannequin, an Armature modifier."""
    import bpy

    from addon.blender.data.mesh import MANNEQUIN_COLOR, MANNEQUIN_KEY, MANNEQUIN_SUFFIX
    from addon.core.bonespace import skeleton_from_rest
    from addon.core.mannequin import build_mannequin

    bones = rig.data.bones
    deform = [b.name for b in bones if b.name.startswith("DEF-")]

    def parent_of(name):
        bone = bones[name].parent
        while bone is not None:
            n = bone.name
            candidate = n if n.startswith("DEF-") else "DEF-" + n[4:] if n.startswith("ORG-") else None
            if candidate and candidate != name and candidate in bones:
                return candidate
            bone = bone.parent
        return None

    parent = {n: parent_of(n) for n in deform}

    def under_head(n):  # the face's deform bones: the mannequin's head is one sphere along the head bone
        n = parent[n]
        while n is not None and n != "DEF-spine.006":
            n = parent[n]
        return n is not None

    deform = [n for n in deform if not under_head(n)]
    order = []

    def visit(n):
        if n is not None and n not in order:
            visit(parent[n])
            order.append(n)

    for n in deform:
        visit(n)
    heads = np.array([bones[n].head_local for n in order])
    tails = np.array([bones[n].tail_local for n in order])
    parents = [order.index(parent[n]) if parent[n] else -1 for n in order]
    leaves = [j not in parents for j in range(len(order))]
    skeleton = skeleton_from_rest(order, parents, heads, tails, leaves, np.eye(4))
    name = rig.name + MANNEQUIN_SUFFIX
    mannequin = build_mannequin(skeleton, name=name)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(mannequin.points.tolist(), [], mannequin.face_indices.reshape(-1, 3).tolist())
    mesh.shade_smooth()
    body = bpy.data.objects.new(name, mesh)
    body[MANNEQUIN_KEY] = True
    for collection in rig.users_collection:
        collection.objects.link(body)
    body.parent = rig
    body.color = MANNEQUIN_COLOR
    groups = [body.vertex_groups.new(name=n) for n in skeleton.names]
    for v, (joints, weights) in enumerate(zip(mannequin.joint_indices.tolist(), mannequin.joint_weights.tolist())):
        for j, w in zip(joints, weights):
            if w > 0.0:
                groups[j].add([v], w, 'ADD')
    body.modifiers.new("Armature", 'ARMATURE').object = rig
    return body


def sixty_bone_rig():
    """The Unreal-named rig with three bones per finger and thumb, and an IK foot bone per side: 60 bones."""
    from addon.core.skeleton import Skeleton

    rig = TARGETS["unreal"]()
    names, parents = list(rig.names), list(rig.parents)
    offsets, tails = list(rig.offsets), list(rig.tails)
    for side in ("l", "r"):
        hand = names.index(f"hand_{side}")
        direction = rig.tails[hand] / np.linalg.norm(rig.tails[hand])
        for finger in ("thumb", "index", "middle", "ring", "pinky"):
            parent = hand
            for k in range(1, 4):
                names.append(f"{finger}_0{k}_{side}")
                parents.append(parent)
                offsets.append(direction * (0.08 if k == 1 else 0.03))
                tails.append(np.full(3, np.nan) if k < 3 else direction * 0.02)
                parent = len(names) - 1
        names.append(f"ik_foot_{side}")
        parents.append(names.index("root"))
        offsets.append(rig.rest_positions()[names.index(f"foot_{side}")])
        tails.append(np.array([0.0, 0.0, 0.1]))
    return Skeleton(names, parents, np.array(offsets), np.array(tails))


def blender_comparison(take) -> dict:
    """Courtside's route (read the take, core.retarget, bake) against Blender's: a Copy Rotation
    constraint (world space) per mapped bone and Copy Location on the hips, then nla.bake with visual
    keying. Both onto the 60-bone rig; the limb directions of both read back against the source's."""
    import bpy

    from addon.blender.data.convert import edit_mode, new_armature
    from addon.blender.data.takes import take_from_armature
    from addon.blender.jobs.bake import bake_take
    from addon.blender.jobs.retarget import retarget_onto
    from addon.core.retarget_map import auto_map

    bpy.ops.wm.read_factory_settings(use_empty=True)
    context, scene = bpy.context, bpy.context.scene
    scene.frame_start, scene.frame_end = 1, take.frames
    source = new_armature(context, take.skeleton, "Source")
    bake_take(scene, source, take, frame_start=1)
    rig = sixty_bone_rig()
    rolls = np.random.default_rng(7).uniform(-np.pi, np.pi, len(rig))  # a studio rig's odd bone rolls
    targets = {}
    for name in ("Courtside", "Courtside, no IK", "Constraints"):
        targets[name] = obj = new_armature(context, rig, name)
        with edit_mode(context, obj) as edit_bones:
            for bone, roll in zip(edit_bones, rolls):
                bone.roll = roll
    ours, theirs = targets["Courtside"], targets["Constraints"]
    start = time.perf_counter()
    source_take = take_from_armature(scene, source)
    result, _ = retarget_onto(scene, source_take, ours, frame_start=1)
    ours_s = time.perf_counter() - start
    retarget_onto(scene, source_take, targets["Courtside, no IK"], ik=False, frame_start=1)

    start = time.perf_counter()
    src_map, dst_map = auto_map(take.skeleton), auto_map(rig)
    for chain, bones in dst_map.chains.items():
        for s_bone, t_bone in zip(src_map.bones(chain), bones):
            constraint = theirs.pose.bones[t_bone].constraints.new('COPY_ROTATION')
            constraint.target, constraint.subtarget = source, s_bone
            if chain == "hips":
                location = theirs.pose.bones[t_bone].constraints.new('COPY_LOCATION')
                location.target, location.subtarget = source, s_bone
    for obj in context.view_layer.objects:
        obj.select_set(obj == theirs)
    context.view_layer.objects.active = theirs
    bpy.ops.object.mode_set(mode='POSE')
    bpy.ops.pose.select_all(action='SELECT')
    bpy.ops.nla.bake(frame_start=1, frame_end=take.frames, only_selected=False, visual_keying=True,
                     clear_constraints=True, bake_types={'POSE'})
    bpy.ops.object.mode_set(mode='OBJECT')
    theirs_s = time.perf_counter() - start

    # Limb bones, and the bones that leave their parent off its axis, where a bone's roll shows.
    pairs = LIMBS + [("hips", f"{s}_upper_leg") for s in ("left", "right")] + \
        [(f"{s}_shoulder", f"{s}_upper_arm") for s in ("left", "right")]
    src_vec = _bone_vectors(take, src_map, pairs)
    legs = [f"{s}_upper_leg" for s in ("left", "right")]
    top = take.world()[1][:, [take.skeleton.index(src_map.chains[c][0]) for c in legs], 2].mean(axis=1)
    out = {"frames": take.frames, "bones": len(rig), "courtside_s": ours_s, "constraints_s": theirs_s,
           "ratio": theirs_s / ours_s, "leg_ratio": result.leg_ratio}
    for name, obj in targets.items():
        back = take_from_armature(scene, obj)
        back_map = auto_map(back.skeleton)
        limbs = _angles(src_vec[:, :len(LIMBS)], _bone_vectors(back, back_map, pairs)[:, :len(LIMBS)])
        off_axis = _angles(src_vec[:, len(LIMBS):], _bone_vectors(back, back_map, pairs)[:, len(LIMBS):])
        top_t = back.world()[1][:, [back.skeleton.index(back_map.chains[c][0]) for c in legs], 2].mean(axis=1)
        out[name] = {"limb_deg": [float(np.median(limbs)), float(limbs.max())],
                     "off_axis_deg": [float(np.median(off_axis)), float(off_axis.max())],
                     "hips_height_ratio": float(np.mean(top_t / top))}
    return out


def contact_sheets(take, folder: Path, cells: int = 4, only=None) -> list[Path]:
    """A Workbench contact sheet of the take on each rig (jobs.preview: the generated mannequin, the ball),
    and of the source, as <folder>/retarget_<rig>.png."""
    import bpy

    from addon.blender.data.convert import new_armature
    from addon.blender.jobs.bake import bake_take
    from addon.blender.jobs.preview import render_contact_sheet
    from addon.blender.jobs.retarget import retarget_onto

    rigs = dict(TARGETS, rigify_metarig=rigify_metarig, rigify_generated=rigify_generated)
    if only:
        rigs = {k: v for k, v in rigs.items() if k in only}
    frames = np.linspace(take.frames * 0.15, take.frames * 0.8, cells).round().astype(int)  # dribble .. stand
    written = []
    for name in (["source"] if not only or "source" in only else []) + list(rigs):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        shown = None
        if name == "rigify_metarig":
            rigify_metarig()  # (from an empty scene itself)
            shown = bpy.context.active_object
        elif name == "rigify_generated":
            shown = rigify_generated()  # (from an empty scene itself), its body on the DEF bones
            deform_mannequin(shown)
        context, scene = bpy.context, bpy.context.scene
        scene.frame_start, scene.frame_end = 1, take.frames
        source = new_armature(context, take.skeleton, "CMU")
        bake_take(scene, source, take, frame_start=1, ball=name == "source")  # one ball: the one shown
        if name == "source":
            shown = source
        else:
            shown = shown or new_armature(context, rigs[name](), name)
            source.hide_render = True
            retarget_onto(scene, take, shown, frame_start=1)
        path = folder / f"retarget_{name}.png"
        render_contact_sheet(scene, shown, path, frames, fps=take.fps, labels=take.labels, cell=(240, 300))
        written.append(path)
    return written


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=14.0, help="length of the showcase (default: all of it)")
    parser.add_argument("--json", type=Path, help="also write the numbers here")
    parser.add_argument("--blender", action="store_true", help="instead: 1,800 frames onto a 60-bone rig, "
                        "Courtside's route against Copy Rotation constraints + nla.bake (the bpy module)")
    parser.add_argument("--sheets", type=Path, metavar="DIR", help="instead: a contact sheet of the take on each "
                        "rig (Workbench, the bpy module) as DIR/retarget_<rig>.png")
    parser.add_argument("--rigs", nargs="+", help="with --sheets: only these (source, mixamo, ..., rigify_generated)")
    args = parser.parse_args(argv)
    if args.sheets:
        bundle = load_bundle(shipped_folder("models") / "default.npz")
        take = synthesize(bundle, load_control_preset("showcase"), args.seconds, None, skeleton_for_bundle(bundle)).take
        for path in contact_sheets(take, args.sheets, only=args.rigs):
            print(path)
        return 0
    if args.blender:
        bundle = load_bundle(shipped_folder("models") / "default.npz")
        take = synthesize(bundle, load_control_preset("showcase"), 60.0, None, skeleton_for_bundle(bundle)).take
        row = blender_comparison(take)
        print(json.dumps(row, indent=2))
        if args.json:
            args.json.write_text(json.dumps(row, indent=2) + "\n")
        return 0
    bundle = load_bundle(shipped_folder("models") / "default.npz")
    take = synthesize(bundle, load_control_preset("showcase"), args.seconds, None, skeleton_for_bundle(bundle)).take
    rigs = dict(TARGETS, rigify_metarig=rigify_metarig)
    rows = [measure(take, name, build()) for name, build in rigs.items()]
    rows.append(measure_rigify_generated(take))
    print(f"showcase: {take.frames} frames at {take.fps:g} fps, {len(take.skeleton)} joints (CMU)\n")
    print("| rig | joints | spine+neck | leg ratio | hips height ratio | direction deg, transfer (median / max) "
          "| after IK (median / max) | feet after IK: bone direction deg (median / max), sole tilt deg (max) | skating m/s target (normalised) / source | planted toe tip cm (median / max) "
          "| held ball to palm cm (median / max) | arm IK short cm (max; frames > 1 cm) | ms |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['rig']} | {r['joints']} | {r['spine_neck']} | {r['leg_ratio']:.4f} | {r['hips_height_ratio']:.4f} "
              f"| {r['dir_deg_transfer'][0]:.1e} / {r['dir_deg_transfer'][1]:.1e} "
              f"| {r['dir_deg_after_ik'][0]:.2f} / {r['dir_deg_after_ik'][1]:.2f} "
              f"(p95 legs {r['dir_deg_after_ik_legs_arms_p95'][0]:.2f}, arms {r['dir_deg_after_ik_legs_arms_p95'][1]:.2f}) "
              f"| {r['foot_dir_deg'][0]:.2f} / {r['foot_dir_deg'][1]:.2f}, {r['sole_tilt_deg'][1]:.1e} "
              f"| {r['skating_target']:.3f} ({r['skating_target_normalised']:.3f}) / {r['skating_source']:.3f} "
              f"| {r['pin_cm'][0]:.2f} / {r['pin_cm'][1]:.2f} ({r['pinned_frames']}) "
              f"| {r['palm_cm'][0]:.2f} / {r['palm_cm'][1]:.2f} ({r['held_frames']}) "
              f"| {r['reach_cm'][1]:.1f}; {r['reach_short_frames']} | {r['ms']:.0f} |")
    motion = root_motion(take)
    print("\nroot motion, unreal rig: | yaw smoothing s | body world m (max) | root height m / non-yaw | "
          "yaw off facing deg (median / max) | yaw accel rms deg/s2 | turn reversals per 10 s | ms |")
    for r in motion:
        print(f"| {r['smoothing_s']:g}{' (default)' if r['default'] else ''} | {r['body_world_m']:.1e} "
              f"| {r['root_height_m']:.0e} / {r['root_non_yaw']:.0e} "
              f"| {r['yaw_off_facing_deg'][0]:.1f} / {r['yaw_off_facing_deg'][1]:.1f} "
              f"| {r['yaw_accel_rms_deg_s2']:.0f} "
              f"| {r['turn_reversals_per_10s']:.1f} | {r['ms']:.0f} |")
    for r in rows:
        if "dir_deg_def_vs_org" in r:
            print(f"\n{r['rig']}: DEF limb directions against the retarget on its ORG bones (the control solve): "
                  f"median {r['dir_deg_def_vs_org'][0]:.1e}, max {r['dir_deg_def_vs_org'][1]:.1e} deg; "
                  f"{r['keyed_bones']} bones keyed; ms: retarget onto the ORG bones + keys on the controls + bake")
    if args.json:
        args.json.write_text(json.dumps({"rigs": rows, "root_motion": motion}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
