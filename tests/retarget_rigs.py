"""Retarget test rigs, built procedurally from the CMU skeleton's rest pose: Mixamo-named with A-pose
arms, Unreal-mannequin-named (a root bone, 5 spine and 2 neck bones, twist bones), Blender-named
with other proportions, 3ds Max Biped-named with one spine and one neck bone. Shared by the tests
and benchmarks/bench_retarget.py."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from addon.core import quat
from addon.core.library import load_clip
from addon.core.skeleton import Skeleton

CMU = Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu"
CMU_CLIP = CMU / "06_02.bvh"


def cmu_skeleton() -> Skeleton:
    return load_clip(CMU_CLIP, use_sidecar=False).skeleton


def _points(cmu: Skeleton):
    """Rest positions of the body's landmarks on the CMU skeleton, and its End Site tails."""
    rest = cmu.rest_positions()
    at = {n: rest[cmu.index(n)] for n in cmu.names}
    tail = {n: cmu.tails[cmu.index(n)] for n in cmu.names}
    return at, tail


def humanoid(names: dict, spine: int, neck: int, *, arm_down_deg: float = 0.0, scale: float = 1.0,
             leg_scale: float = 1.0, root: str | None = None, twist: str | None = None,
             ankle_lift: float = 0.0) -> Skeleton:
    """A humanoid with the CMU skeleton's landmarks. `names`: hips, spine (a format with {i}),
    neck ({i}), head and per part a format with {side} ('L'/'R' style given by names['sides']).
    Arms turned down by `arm_down_deg` about the forward axis (an A-pose); legs `leg_scale` as long; the
    ankles `ankle_lift` higher above the toes (a taller foot, the shin shorter), before `scale`."""
    at, tail = _points(cmu_skeleton())
    joints = []  # (name, parent, world rest position, tail or None)
    if root:
        joints.append((root, None, np.array([at["Hips"][0], at["Hips"][1], 0.0]), None))
    hips = at["Hips"].copy()
    hips[2] = at["LeftUpLeg"][2] + leg_scale * (at["Hips"][2] - at["LeftUpLeg"][2])
    lift = hips[2] - at["Hips"][2]
    joints.append((names["hips"], root, hips, None))
    top = at["Neck"] + [0, 0, lift]
    base = at["LowerBack"] + [0, 0, lift]
    parent = names["hips"]
    for i in range(spine):
        n = names["spine"].format(i=i + 1)
        joints.append((n, parent, base + (top - base) * i / spine, None))
        parent = n
    chest = parent
    head = at["Head"] + [0, 0, lift]
    for i in range(neck):
        n = names["neck"].format(i=i + 1)
        joints.append((n, parent, top + (head - top) * i / neck, None))
        parent = n
    joints.append((names["head"], parent, head, tail["Head"]))
    forward = np.cross(at["LeftUpLeg"] - at["RightUpLeg"], [0.0, 0.0, 1.0])
    forward /= np.linalg.norm(forward)
    for side, cmu_side, sign in (names["sides"][0], "Left", 1.0), (names["sides"][1], "Right", -1.0):
        n = {part: names[part].format(side=side) for part in ("shoulder", "upper_arm", "forearm", "hand",
                                                               "upper_leg", "lower_leg", "foot", "toe")}
        # The arm hangs lower about the shoulder joint: left arm down = turn about +forward.
        turn = quat.from_axis_angle(forward, np.radians(sign * arm_down_deg))
        pivot = at[f"{cmu_side}Arm"] + [0, 0, lift]

        def arm(point):
            return pivot + quat.rotate(turn, point + [0, 0, lift] - pivot)

        joints.append((n["shoulder"], chest, at[f"{cmu_side}Shoulder"] + [0, 0, lift], None))
        joints.append((n["upper_arm"], n["shoulder"], pivot, None))
        joints.append((n["forearm"], n["upper_arm"], arm(at[f"{cmu_side}ForeArm"]), None))
        hand_end = at[f"{cmu_side}HandIndex1"]  # (CMU's FingerBase sits on the wrist)
        joints.append((n["hand"], n["forearm"], arm(at[f"{cmu_side}Hand"]),
                       quat.rotate(turn, hand_end - at[f"{cmu_side}Hand"])))
        if twist:
            mid = (joints[-3][2] + joints[-2][2]) / 2
            joints.append((twist.format(side=side), n["upper_arm"], mid, None))
        hip = at[f"{cmu_side}UpLeg"].copy()
        hip[2] = hips[2] + (at[f"{cmu_side}UpLeg"][2] - at["Hips"][2])

        def leg(point):
            return hip + leg_scale * (point - at[f"{cmu_side}UpLeg"])

        joints.append((n["upper_leg"], names["hips"], hip, None))
        joints.append((n["lower_leg"], n["upper_leg"], leg(at[f"{cmu_side}Leg"]), None))
        joints.append((n["foot"], n["lower_leg"], leg(at[f"{cmu_side}Foot"]) + [0, 0, ankle_lift], None))
        joints.append((n["toe"], n["foot"], leg(at[f"{cmu_side}ToeBase"]), leg_scale * tail[f"{cmu_side}ToeBase"]))
    order = [j[0] for j in joints]
    parents = [order.index(p) if p else -1 for _, p, _, _ in joints]
    pos = np.array([j[2] for j in joints])
    offsets = pos - np.where(np.array(parents)[:, None] < 0, 0.0, pos[np.maximum(parents, 0)])
    tails = np.array([np.full(3, np.nan) if t is None else t for *_, t in joints])
    return Skeleton(order, parents, offsets * scale, tails * scale)


MIXAMO = dict(hips="mixamorig:Hips", spine="mixamorig:Spine{i}", neck="mixamorig:Neck", head="mixamorig:Head",
              sides=("Left", "Right"), shoulder="mixamorig:{side}Shoulder", upper_arm="mixamorig:{side}Arm",
              forearm="mixamorig:{side}ForeArm", hand="mixamorig:{side}Hand", upper_leg="mixamorig:{side}UpLeg",
              lower_leg="mixamorig:{side}Leg", foot="mixamorig:{side}Foot", toe="mixamorig:{side}ToeBase")
UNREAL = dict(hips="pelvis", spine="spine_0{i}", neck="neck_0{i}", head="head", sides=("l", "r"),
              shoulder="clavicle_{side}", upper_arm="upperarm_{side}", forearm="lowerarm_{side}", hand="hand_{side}",
              upper_leg="thigh_{side}", lower_leg="calf_{side}", foot="foot_{side}", toe="ball_{side}")
BLENDER = dict(hips="hips", spine="spine.00{i}", neck="neck.00{i}", head="head", sides=("L", "R"),
               shoulder="shoulder.{side}", upper_arm="upper_arm.{side}", forearm="forearm.{side}", hand="hand.{side}",
               upper_leg="thigh.{side}", lower_leg="shin.{side}", foot="foot.{side}", toe="toe.{side}")
BIPED = dict(hips="Bip01 Pelvis", spine="Bip01 Spine", neck="Bip01 Neck", head="Bip01 Head", sides=("L", "R"),
             shoulder="Bip01 {side} Clavicle", upper_arm="Bip01 {side} UpperArm", forearm="Bip01 {side} Forearm",
             hand="Bip01 {side} Hand", upper_leg="Bip01 {side} Thigh", lower_leg="Bip01 {side} Calf",
             foot="Bip01 {side} Foot", toe="Bip01 {side} Toe0")


def mixamo_rig() -> Skeleton:
    """Mixamo names, 3 spine bones (Spine1..3 here) and 1 neck, A-pose arms (45 degrees down)."""
    return humanoid(MIXAMO, 3, 1, arm_down_deg=45.0)


def unreal_rig(scale: float = 1.0) -> Skeleton:
    """Unreal mannequin names: root, pelvis, spine_01..05, neck_01..02, twist bones, arms 35 degrees
    down, legs 8 % longer. scale=100 gives the mannequin's centimetres."""
    return humanoid(UNREAL, 5, 2, arm_down_deg=35.0, leg_scale=1.08, root="root",
                    twist="upperarm_twist_01_{side}", scale=scale)


def blender_rig() -> Skeleton:
    """Blender .L/.R names, 3 spine and 2 neck bones, a 1.2 times larger body with legs 10 % longer still."""
    return humanoid(BLENDER, 3, 2, scale=1.2, leg_scale=1.1)


def biped_rig() -> Skeleton:
    """3ds Max Biped names, one spine bone and one neck bone (the source's chains collapse)."""
    return humanoid(BIPED, 1, 1, arm_down_deg=10.0)


def tall_foot_rig() -> Skeleton:
    """Blender names, the ankles 4 cm higher above the toes (6.7 cm above the sole, Rigify's metarig: 6.9; CMU:
    2.7), so the same foot rotation puts the toe tip elsewhere relative to the ankle."""
    return humanoid(BLENDER, 3, 2, ankle_lift=0.04)


TARGETS = {"mixamo": mixamo_rig, "unreal": unreal_rig, "blender": blender_rig, "biped": biped_rig}


def rolled_rest(skeleton: Skeleton, seed: int = 3) -> np.ndarray:
    """Armature-space rest rotations (J, 4) with arbitrary bone rolls: what a studio rig's bones hold."""
    rng = np.random.default_rng(seed)
    return quat.normalize(rng.normal(size=(len(skeleton), 4)))


def enable_rigify():
    """Blender's Rigify add-on (in the bpy wheel's addons_core), enabled as a default add-on: its register()
    reads its preferences, which exist only then; with default_set=False it stops before declaring its rig
    parameters, the metarig can still be added but generating fails ('RigifyParameters' object has no
    attribute 'make_custom_pivot'), and the half-registered add-on cannot be enabled again in the process.
    Userprefs are not saved (use_preferences_save off)."""
    import addon_utils
    import bpy

    bpy.context.preferences.use_preferences_save = False
    module = addon_utils.enable("rigify", default_set=True)
    if module is None or "rigify" not in bpy.context.preferences.addons:
        raise RuntimeError("Blender's Rigify add-on could not be enabled (enabled earlier without default_set?)")
    return module
