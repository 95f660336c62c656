"""Bone maps for retargeting (core.retarget_map) and the rig name families core.roles reads for
them: Rigify DEF- / ORG- bones and FK controls, Mixamo, the Unreal mannequin, 3ds Max Biped."""
import json

import pytest

from addon.core.errors import CourtsideError
from addon.core.retarget_map import BoneMap, auto_map, read_bone_map, save_bone_map
from addon.core.roles import classify, detect_roles, mirror_name
from addon.core.skeleton import Skeleton

from retarget_rigs import TARGETS, biped_rig, cmu_skeleton, unreal_rig


@pytest.mark.parametrize("name,side,role,mirror", [
    ("DEF-thigh.L", "left", "upper_leg", "DEF-thigh.R"),                 # Rigify deform bones
    ("DEF-thigh.L.001", "left", "upper_leg", "DEF-thigh.R.001"),         # ... and their segments
    ("ORG-shin.R", "right", "lower_leg", "ORG-shin.L"),
    ("DEF-upper_arm.L.001", "left", "upper_arm", "DEF-upper_arm.R.001"),
    ("DEF-shoulder.L", "left", "shoulder", "DEF-shoulder.R"),
    ("DEF-toe.L", "left", "toe", "DEF-toe.R"),
    ("upper_arm_fk.L", "left", "upper_arm", "upper_arm_fk.R"),           # Rigify FK controls
    ("thigh_fk.R", "right", "upper_leg", "thigh_fk.L"),
    ("shin_fk.L", "left", "lower_leg", "shin_fk.R"),
    ("hand_fk.L", "left", "hand", "hand_fk.R"),
    ("upper_arm_ik.L", "left", None, "upper_arm_ik.R"),                  # rig machinery: no body part
    ("MCH-thigh_parent.L", "left", None, "MCH-thigh_parent.R"),
    ("DEF-pelvis.L", "left", None, "DEF-pelvis.R"),
    ("thigh_l", "left", "upper_leg", "thigh_r"),                         # Unreal mannequin
    ("calf_l", "left", "lower_leg", "calf_r"),
    ("foot_l", "left", "foot", "foot_r"),
    ("ball_l", "left", "toe", "ball_r"),
    ("clavicle_l", "left", "shoulder", "clavicle_r"),
    ("upperarm_l", "left", "upper_arm", "upperarm_r"),
    ("lowerarm_r", "right", "forearm", "lowerarm_l"),
    ("upperarm_twist_01_l", "left", None, "upperarm_twist_01_r"),
    ("ik_foot_l", "left", None, "ik_foot_r"),
    ("Bip01 L UpperArm", "left", "upper_arm", "Bip01 R UpperArm"),       # 3ds Max Biped
    ("Bip01 R Forearm", "right", "forearm", "Bip01 L Forearm"),
    ("Bip01 L Toe0", "left", "toe", "Bip01 R Toe0"),
    ("mixamorig:LeftToeBase", "left", "toe", "mixamorig:RightToeBase"),  # Mixamo
])
def test_rig_names(name, side, role, mirror):
    assert classify(name) == (side, role)
    assert mirror_name(name) == mirror


@pytest.mark.parametrize("name,role", [("DEF-spine", "hips"), ("DEF-spine.001", "spine"), ("ORG-spine.003", "spine"),
                                       ("DEF-spine.004", "neck"), ("DEF-spine.005", "neck"), ("DEF-spine.006", "head"),
                                       ("pelvis", "hips"), ("spine_05", "spine"), ("neck_02", "neck"),
                                       ("Bip01 Pelvis", "hips"), ("Bip01", None), ("tweak_spine", None),
                                       ("ball", "ball")])
def test_rig_centre_names(name, role):
    assert classify(name) == (None, role)


def _skeleton(joints):
    names = [n for n, _ in joints]
    return Skeleton(names, [names.index(p) if p else -1 for _, p in joints], [[0, 0, 0.1]] * len(names))


def test_rigify_deform_chain_roles():
    joints = [("root", None), ("DEF-spine", "root")] + [(f"DEF-spine.00{i}", f"DEF-spine.00{i - 1}" if i > 1 else
                                                         "DEF-spine") for i in range(1, 7)]
    for s in "LR":
        joints += [(f"DEF-thigh.{s}", "DEF-spine"), (f"DEF-thigh.{s}.001", f"DEF-thigh.{s}"),
                   (f"DEF-shin.{s}", f"DEF-thigh.{s}.001"), (f"DEF-foot.{s}", f"DEF-shin.{s}"),
                   (f"DEF-toe.{s}", f"DEF-foot.{s}"), (f"DEF-shoulder.{s}", "DEF-spine.003"),
                   (f"DEF-upper_arm.{s}", f"DEF-shoulder.{s}"), (f"DEF-forearm.{s}", f"DEF-upper_arm.{s}"),
                   (f"DEF-hand.{s}", f"DEF-forearm.{s}")]
    bone_map = auto_map(_skeleton(joints))
    assert bone_map.missing() == []
    assert bone_map.chains["hips"] == ["DEF-spine"]  # the root bone is not the hips
    assert bone_map.chains["spine"] == ["DEF-spine.001", "DEF-spine.002", "DEF-spine.003"]
    assert bone_map.chains["neck"] == ["DEF-spine.004", "DEF-spine.005"]
    assert bone_map.chains["head"] == ["DEF-spine.006"]
    assert bone_map.chains["left_upper_leg"] == ["DEF-thigh.L"] and bone_map.chains["left_lower_leg"] == ["DEF-shin.L"]


def test_rigify_metarig_names_and_a_generated_rig_refused():
    joints = [("spine", None)] + [(f"spine.00{i}", f"spine.00{i - 1}" if i > 1 else "spine") for i in range(1, 7)]
    for s in "LR":
        joints += [(f"pelvis.{s}", "spine"), (f"thigh.{s}", "spine"), (f"shin.{s}", f"thigh.{s}"),
                   (f"foot.{s}", f"shin.{s}"), (f"toe.{s}", f"foot.{s}"), (f"heel.02.{s}", f"shin.{s}"),
                   (f"shoulder.{s}", "spine.003"), (f"upper_arm.{s}", f"shoulder.{s}"),
                   (f"forearm.{s}", f"upper_arm.{s}"), (f"hand.{s}", f"forearm.{s}"), (f"palm.01.{s}", f"hand.{s}")]
    bone_map = auto_map(_skeleton(joints))
    assert bone_map.missing() == [] and bone_map.chains["hips"] == ["spine"] and bone_map.chains["head"] == ["spine.006"]
    assert bone_map.chains["spine"] == ["spine.001", "spine.002", "spine.003"]
    assert bone_map.chains["neck"] == ["spine.004", "spine.005"]
    # A generated rig (ORG- and MCH- bones) is mapped to its FK controls; without them it is refused by name.
    generated = _skeleton(joints + [("ORG-spine", "spine"), ("MCH-torso.parent", "spine")])
    with pytest.raises(CourtsideError, match="Rigify rig 'rig' lacks the FK controls for hips, head, left_upper_arm"):
        auto_map(generated, "rig")


def test_unreal_root_and_biped_pelvis_are_not_mistaken():
    roles = detect_roles(unreal_rig())
    assert roles["hips"] == "pelvis" and roles["left_toe"] == "ball_l" and roles["left_shoulder"] == "clavicle_l"
    assert roles["spine"] == ["spine_01", "spine_02", "spine_03", "spine_04", "spine_05", "neck_01", "neck_02"]
    assert detect_roles(biped_rig())["hips"] == "Bip01 Pelvis"


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_every_test_rig_maps_completely(name):
    bone_map = auto_map(TARGETS[name]())
    assert bone_map.missing() == []
    assert all(len(bone_map.chains[c]) == 1 for c in bone_map.chains if c not in ("spine", "neck"))


def test_cmu_map():
    bone_map = auto_map(cmu_skeleton())
    assert bone_map.chains["spine"] == ["LowerBack", "Spine", "Spine1"] and bone_map.chains["neck"] == ["Neck", "Neck1"]
    assert bone_map.chains["left_toe"] == ["LeftToeBase"] and bone_map.missing() == []


def test_preset_round_trip_and_file_name(tmp_path):
    bone_map = auto_map(unreal_rig(), name="../../my rig: v2")
    path = save_bone_map(tmp_path, bone_map)
    assert path.parent == tmp_path and path.name == "my rig_ v2.json"
    back = read_bone_map(path)
    assert back.name == bone_map.name and back.chains == bone_map.chains


@pytest.mark.parametrize("change,problem", [
    (lambda d: d.update(format="other"), 'field "format"'),
    (lambda d: d.update(version=2), "newer"),
    (lambda d: d.update(version=True), 'field "version"'),
    (lambda d: d.update(name=""), 'field "name"'),
    (lambda d: d.update(extra=1), "unknown fields extra"),
    (lambda d: d.update(chains=[]), 'field "chains"'),
    (lambda d: d["chains"].update(tail=["x"]), 'field "chains.tail": unknown chain'),
    (lambda d: d["chains"].update(hips="pelvis"), 'field "chains.hips" must be a list'),
    (lambda d: d["chains"].update(hips=["pelvis", "root"]), "holds one bone, not 2"),
    (lambda d: d["chains"].update(head=["pelvis"]), "already mapped to hips"),
    (lambda d: d["chains"].update(spine=["spine_01", 3]), 'field "chains.spine" must be a list'),
])
def test_preset_fields_are_checked(tmp_path, change, problem):
    data = auto_map(unreal_rig(), "rig").to_json()
    change(data)
    path = tmp_path / "rig.json"
    path.write_text(json.dumps(data))
    with pytest.raises(CourtsideError, match=problem) as info:
        read_bone_map(path)
    assert str(path) in str(info.value)


def test_check_against_names_missing_chains_and_absent_bones():
    skeleton = unreal_rig()
    with pytest.raises(CourtsideError, match="no bones for left_hand, right_foot"):
        BoneMap("x", {c: v for c, v in auto_map(skeleton).chains.items() if c not in ("left_hand", "right_foot")}
                ).check_against(skeleton)
    with pytest.raises(CourtsideError, match="does not have: hand_x"):
        BoneMap("x", {**auto_map(skeleton).chains, "left_hand": ["hand_x"]}).check_against(skeleton)
    assert auto_map(skeleton).check_against(skeleton).missing() == []


def _generated_rigify_names():
    """The bones of a rig generated from Rigify's human metarig that the retarget uses (a few of its 706)."""
    names = ["root", "MCH-torso.parent", "torso", "hips", "chest", "spine_fk", "neck", "head", "ORG-spine"]
    names += [f"spine_fk.00{i}" for i in (1, 2, 3)] + [f"ORG-spine.00{i}" for i in range(1, 7)]
    for s in "LR":
        names += [f"{c}.{s}" for c in ("shoulder", "upper_arm_fk", "forearm_fk", "hand_fk", "thigh_fk", "shin_fk",
                                       "foot_fk", "toe_fk", "thigh_parent", "upper_arm_parent", "MCH-thigh_parent")]
        names += [f"ORG-{b}.{s}" for b in ("shoulder", "upper_arm", "forearm", "hand", "thigh", "shin", "foot", "toe")]
    return names


def test_generated_rigify_rig_maps_to_its_fk_controls_and_org_bones():
    from addon.core.retarget_map import rigify_controls

    names = _generated_rigify_names()
    rig = rigify_controls(names)
    assert rig.controls.chains["hips"] == ["torso"] and rig.controls.chains["spine"] == ["spine_fk.001", "spine_fk.002",
                                                                                          "spine_fk.003"]
    assert rig.controls.chains["left_upper_leg"] == ["thigh_fk.L"] and rig.controls.chains["right_toe"] == ["toe_fk.R"]
    assert rig.proxy.chains["neck"] == ["ORG-spine.004", "ORG-spine.005"] and rig.proxy.chains["head"] == ["ORG-spine.006"]
    assert rig.proxy.chains["left_lower_leg"] == ["ORG-shin.L"] and rig.driven["spine_fk"] == ["ORG-spine"]
    # The ORG bones as one body: the spine a chain, legs under the hips, arms under the chest.
    parent = {n: (rig.proxy_names[p] if p >= 0 else None) for n, p in zip(rig.proxy_names, rig.proxy_parents)}
    assert parent["ORG-spine.004"] == "ORG-spine.003" and parent["ORG-thigh.R"] == "ORG-spine"
    assert parent["ORG-shoulder.L"] == "ORG-spine.003" and parent["ORG-hand.L"] == "ORG-forearm.L"
    assert ("thigh_parent.L", "IK_FK", 1.0) in rig.switches and ("torso", "head_follow", 1.0) in rig.switches
    assert rig.at_rest == ["hips", "chest"] and "torso" in rig.keyed and "spine_fk" in rig.keyed
    # A row naming a bone that is no FK control, or a control the rig lacks, is refused by name.
    bad = BoneMap(name="mine", chains=dict(rig.controls.chains, left_hand=["ORG-hand.L"]))
    with pytest.raises(CourtsideError, match="'ORG-hand.L' \\(left_hand\\) is not one of the FK controls"):
        rigify_controls(names, bad)
    without = [n for n in names if n != "shin_fk.R"]
    with pytest.raises(CourtsideError, match="lacks the FK controls for right_lower_leg"):
        rigify_controls(without)
    # The core transfer refuses the whole rig (its bones follow constraints): it is baked in Blender.
    from addon.core.retarget import PoseTransfer
    from retarget_rigs import TARGETS

    with pytest.raises(CourtsideError, match="generated Rigify rig.*FK controls in Blender"):
        PoseTransfer(TARGETS["mixamo"](), _skeleton([(n, None) for n in names]))
