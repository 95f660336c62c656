"""Bone roles and mirror pairs across naming conventions."""
from pathlib import Path

import numpy as np
import pytest

from addon.core.roles import classify, detect_roles, mirror_name, mirror_pairs, missing_roles
from addon.core.skeleton import Skeleton

BALLPLAY = Path(__file__).resolve().parents[2] / "shared" / "data" / "ballplay"


@pytest.mark.parametrize("name,side,role,mirror", [
    ("LeftUpLeg", "left", "upper_leg", "RightUpLeg"),            # CMU MotionBuilder
    ("LHipJoint", "left", "hip_joint", "RHipJoint"),
    ("RThumb", "right", "finger", "LThumb"),
    ("RightToeBase", "right", "toe", "LeftToeBase"),
    ("mixamorig:LeftForeArm", "left", "forearm", "mixamorig:RightForeArm"),  # Mixamo
    ("mixamorig:RightHandIndex1", "right", "finger", "mixamorig:LeftHandIndex1"),
    ("Bip01 L Thigh", "left", "upper_leg", "Bip01 R Thigh"),      # 3ds Max Biped
    ("Bip01 R Calf", "right", "lower_leg", "Bip01 L Calf"),
    ("Bip01 L Clavicle", "left", "shoulder", "Bip01 R Clavicle"),
    ("thigh.L", "left", "upper_leg", "thigh.R"),                  # Blender / Rigify
    ("hand_r", "right", "hand", "hand_l"),                        # Unreal
    ("lowerarm_l", "left", "forearm", "lowerarm_r"),
    ("L_Foot", "left", "foot", "R_Foot"),
    ("LeftToe", "left", "toe", "RightToe"),                       # paper-style 26-bone set
    ("L_Wrist", "left", "hand", "R_Wrist"),                       # keypoint / SMPL-style sets
    ("left_wrist", "left", "hand", "right_wrist"),
    ("l_hand", "left", "hand", "r_hand"),
    ("L_Ankle", "left", "foot", "R_Ankle"),
    ("L_Toe", "left", "toe", "R_Toe"),
    ("left_big_toe", "left", "toe", "right_big_toe"),
    ("L_Index1", "left", "finger", "R_Index1"),
    ("R_Pinky1", "right", "finger", "L_Pinky1"),
    ("L_Thorax", "left", "shoulder", "R_Thorax"),
    ("L_Hip", "left", "hip_joint", "R_Hip"),                      # the hierarchy decides (test below)
    ("lhand", "left", "hand", "rhand"),                           # 3ds Max BVH / CMU ASF
    ("rhand", "right", "hand", "lhand"),
    ("LFingers", "left", "finger", "RFingers"),
    ("lfemur", "left", "upper_leg", "rfemur"),
    ("rradius", "right", "forearm", "lradius"),
    ("lclavicle", "left", "shoulder", "rclavicle"),
])
def test_side_role_and_mirror_name(name, side, role, mirror):
    assert classify(name) == (side, role)
    assert mirror_name(name) == mirror


@pytest.mark.parametrize("name,role", [("Hips", "hips"), ("mixamorig:Hips", "hips"), ("Bip01 Pelvis", "hips"),
                                       ("Spine1", "spine"), ("Neck1", "neck"), ("Head", "head"),
                                       ("Ball", "ball"), ("basketball", "ball"), ("Pelvis", "hips"),
                                       ("Spine3", "spine"), ("Neck", "neck"), ("thorax", "spine"),
                                       ("upperneck", "neck"), ("lowerback", "spine"), ("root", "hips")])
def test_centre_roles(name, role):
    assert classify(name) == (None, role)
    assert mirror_name(name) is None


def test_cmu_roles_and_pairs(cmu):
    from addon.core.bvh import read_bvh

    bvh = read_bvh(cmu / "06_02.bvh")
    roles = detect_roles(Skeleton(bvh.names, bvh.parents, bvh.offsets, bvh.tails))
    assert missing_roles(roles) == []
    assert roles["left_foot"] == "LeftFoot" and roles["right_toe"] == "RightToeBase"
    assert roles["left_hand"] == "LeftHand" and roles["head"] == "Head" and roles["hips"] == "Hips"
    assert roles["spine"] == ["LowerBack", "Spine", "Spine1", "Neck", "Neck1"]
    assert "LThumb" not in roles["posture"] and "LeftHand" in roles["posture"]
    pairs = mirror_pairs(bvh.names)
    assert ("LeftUpLeg", "RightUpLeg") in pairs and ("LThumb", "RThumb") in pairs and len(pairs) == 12


def test_mixamo_skeleton_roles():
    names = ["mixamorig:Hips", "mixamorig:Spine", "mixamorig:Spine1", "mixamorig:Neck", "mixamorig:Head",
             "mixamorig:LeftUpLeg", "mixamorig:LeftLeg", "mixamorig:LeftFoot", "mixamorig:LeftToeBase",
             "mixamorig:RightUpLeg", "mixamorig:RightLeg", "mixamorig:RightFoot", "mixamorig:RightToeBase",
             "mixamorig:LeftArm", "mixamorig:LeftForeArm", "mixamorig:LeftHand",
             "mixamorig:RightArm", "mixamorig:RightForeArm", "mixamorig:RightHand"]
    parents = [-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 2, 13, 14, 2, 16, 17]
    roles = detect_roles(Skeleton(names, parents, [[0, 0, 0.1]] * len(names)))
    assert missing_roles(roles) == []
    assert roles["spine"] == ["mixamorig:Spine", "mixamorig:Spine1", "mixamorig:Neck"]
    assert len(mirror_pairs(names)) == 7


def _skeleton(joints):
    """Skeleton from (name, parent name or None) pairs in order, 10 cm bones."""
    names = [n for n, _ in joints]
    return Skeleton(names, [names.index(p) if p else -1 for _, p in joints], [[0, 0, 0.1]] * len(names))


def _limbs(prefix_l, prefix_r, upper_arm, forearm, hand, upper_leg, knee, ankle, toe, chest, collar=None, root="Pelvis"):
    joints = []
    for p in (prefix_l, prefix_r):
        joints += [(p + upper_leg, root), (p + knee, p + upper_leg), (p + ankle, p + knee), (p + toe, p + ankle)]
        arm_parent = chest
        if collar:
            joints.append((p + collar, chest))
            arm_parent = p + collar
        joints += [(p + upper_arm, arm_parent), (p + forearm, p + upper_arm), (p + hand, p + forearm)]
    return joints


def test_keypoint_names_hip_and_shoulder_are_the_upper_limbs():
    joints = [("Pelvis", None), ("Spine1", "Pelvis"), ("Spine2", "Spine1"), ("Spine3", "Spine2"), ("Neck", "Spine3"),
              ("Head", "Neck")]
    joints += _limbs("L_", "R_", "Shoulder", "Elbow", "Wrist", "Hip", "Knee", "Ankle", "Toe", "Spine3", "Collar")
    joints += [("L_Index1", "L_Wrist"), ("L_Pinky1", "L_Wrist"), ("R_Index1", "R_Wrist"), ("R_Pinky1", "R_Wrist")]
    roles = detect_roles(_skeleton(joints))
    assert missing_roles(roles) == []
    assert (roles["left_upper_leg"], roles["left_lower_leg"], roles["left_foot"]) == ("L_Hip", "L_Knee", "L_Ankle")
    assert (roles["right_shoulder"], roles["right_upper_arm"], roles["right_hand"]) == ("R_Collar", "R_Shoulder", "R_Wrist")
    assert "left_hip_joint" not in roles and roles["spine"] == ["Spine1", "Spine2", "Spine3", "Neck"]
    assert "L_Index1" not in roles["posture"] and "L_Wrist" in roles["posture"]

    coco = [("pelvis", None), ("neck", "pelvis"), ("head", "neck")]
    coco += _limbs("left_", "right_", "shoulder", "elbow", "wrist", "hip", "knee", "ankle", "big_toe", "neck",
                   root="pelvis")
    roles = detect_roles(_skeleton(coco))
    assert missing_roles(roles) == []
    assert (roles["left_upper_arm"], roles["left_upper_leg"], roles["right_toe"]) == ("left_shoulder", "left_hip",
                                                                                     "right_big_toe")
    assert "left_shoulder" not in roles  # no collar joint: the shoulder point starts the upper arm


def test_3ds_max_names_hands_and_fingers_paired():
    joints = [("Hips", None), ("Chest", "Hips"), ("Chest2", "Chest"), ("Neck", "Chest2"), ("Head", "Neck")]
    joints += _limbs("Left", "Right", "Shoulder", "Elbow", "Wrist", "Hip", "Knee", "Ankle", "Toe", "Chest2", "Collar",
                     root="Hips")
    for side, s in (("Left", "l"), ("Right", "r")):
        joints += [(f"{s}hand", f"{side}Wrist"), (f"{s.upper()}Fingers", f"{s}hand"), (f"{s.upper()}Thumb", f"{side}Wrist")]
    skeleton = _skeleton(joints)
    roles = detect_roles(skeleton)
    assert missing_roles(roles) == []
    assert (roles["left_shoulder"], roles["left_upper_arm"], roles["left_hand"]) == ("LeftCollar", "LeftShoulder",
                                                                                     "LeftWrist")
    assert roles["right_upper_leg"] == "RightHip" and roles["right_lower_leg"] == "RightKnee"
    assert not {"lhand", "rhand", "LFingers", "RFingers", "LThumb", "RThumb"} & set(roles["posture"])
    assert "LeftWrist" in roles["posture"]
    pairs = mirror_pairs(skeleton.names)
    assert ("lhand", "rhand") in pairs and ("LFingers", "RFingers") in pairs and len(pairs) == 11

    no_collar = [(n, "Chest2" if p in ("LeftCollar", "RightCollar") else p) for n, p in joints if "Collar" not in n]
    roles = detect_roles(_skeleton(no_collar))
    assert roles["left_upper_arm"] == "LeftShoulder" and "left_shoulder" not in roles


def test_mixamo_shoulder_stays_the_collar():
    names = ["mixamorig:Hips", "mixamorig:Spine", "mixamorig:LeftShoulder", "mixamorig:LeftArm",
             "mixamorig:LeftForeArm", "mixamorig:LeftHand", "mixamorig:LeftUpLeg", "mixamorig:LeftLeg"]
    roles = detect_roles(Skeleton(names, [-1, 0, 1, 2, 3, 4, 0, 6], [[0, 0, 0.1]] * len(names)))
    assert roles["left_shoulder"] == "mixamorig:LeftShoulder" and roles["left_upper_arm"] == "mixamorig:LeftArm"
    assert roles["left_upper_leg"] == "mixamorig:LeftUpLeg"


def test_every_ballplay_skeleton_has_hands_feet_hips_and_head():
    files = sorted(BALLPLAY.glob("*.npz"))
    assert len(files) >= 51, f"ballplay clips missing in {BALLPLAY}"
    for path in files:
        with np.load(path, allow_pickle=False) as data:
            names, parents = [str(n) for n in data["names"]], data["parents"]
        roles = detect_roles(Skeleton(names, parents, np.zeros((len(names), 3))))
        assert missing_roles(roles) == [], path.name
        assert (roles["left_hand"], roles["right_hand"], roles["left_foot"], roles["right_foot"]) == (
            "L_Wrist", "R_Wrist", "L_Ankle", "R_Ankle"), path.name
        assert (roles["hips"], roles["head"], roles["left_toe"]) == ("Pelvis", "Head", "L_Toe"), path.name
        assert (roles["left_upper_leg"], roles["left_upper_arm"], roles["left_shoulder"]) == (
            "L_Hip", "L_Shoulder", "L_Thorax"), path.name
        assert not any("Index" in n or "Thumb" in n for n in roles["posture"]) and len(roles["posture"]) == 23
        assert len(mirror_pairs(names)) == 23
