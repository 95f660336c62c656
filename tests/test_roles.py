"""Bone roles and mirror pairs across naming conventions."""
import pytest

from addon.core.roles import classify, detect_roles, mirror_name, mirror_pairs, missing_roles
from addon.core.skeleton import Skeleton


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
])
def test_side_role_and_mirror_name(name, side, role, mirror):
    assert classify(name) == (side, role)
    assert mirror_name(name) == mirror


@pytest.mark.parametrize("name,role", [("Hips", "hips"), ("mixamorig:Hips", "hips"), ("Bip01 Pelvis", "hips"),
                                       ("Spine1", "spine"), ("Neck1", "neck"), ("Head", "head"),
                                       ("Ball", "ball"), ("basketball", "ball")])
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
