"""Retargeting onto a rig that Rigify generates from its human metarig, in the bpy wheel: the take is keyed
on the rig's FK controls (the limbs switched to FK on the strip) and the rig's own constraints move its
DEF bones, which are read back as Blender evaluates them and compared with the source: limb directions
(the transfer alone), planted toe tips and the held ball (with the contact IK). A rig that lacks a control
is refused by name and keeps its animation."""
from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

pytestmark = pytest.mark.blender

from addon.blender.data.armature import sample_pose  # noqa: E402
from addon.blender.data.convert import new_armature  # noqa: E402
from addon.blender.data.takes import baked_strips  # noqa: E402
from addon.blender.jobs.bake import bake_take  # noqa: E402
from addon.blender.jobs.retarget import proxy_skeleton, retarget_onto  # noqa: E402
from addon.core import quat  # noqa: E402
from addon.core.retarget import retarget  # noqa: E402
from addon.core.retarget_map import rigify_controls  # noqa: E402
from addon.core.runtime.rig import HAND_OFFSET  # noqa: E402

from blender_fixtures import registered  # noqa: E402,F401
from retarget_rigs import enable_rigify  # noqa: E402

DEF_LIMBS = {"upper_arm": "DEF-upper_arm", "forearm": "DEF-forearm", "hand": "DEF-hand", "upper_leg": "DEF-thigh",
             "lower_leg": "DEF-shin", "foot": "DEF-foot", "toe": "DEF-toe"}
SOURCE_LIMBS = {"upper_arm": "Arm", "forearm": "ForeArm", "hand": "Hand", "upper_leg": "UpLeg", "lower_leg": "Leg",
                "foot": "Foot", "toe": "ToeBase"}
BONES = [("upper_arm", "forearm"), ("forearm", "hand"), ("upper_leg", "lower_leg"), ("lower_leg", "foot"),
         ("foot", "toe")]
SIDES = {"L": "Left", "R": "Right"}


@pytest.fixture(scope="module")
def showcase():
    """Four seconds of the showcase from the default network: contacts, a ball held and dribbled."""
    from addon.core.bundle import load_bundle
    from addon.core.control_curves import load_control_preset
    from addon.core.presets import shipped_folder
    from addon.core.runtime.rig import skeleton_for_bundle
    from addon.core.synthesis import synthesize

    bundle = load_bundle(shipped_folder("models") / "default.npz")
    return synthesize(bundle, load_control_preset("showcase"), 4.0, None, skeleton_for_bundle(bundle)).take


@pytest.fixture(scope="module")
def rigify_blend(tmp_path_factory, registered):  # noqa: F811
    """A .blend with the rig Rigify generates from its human metarig (the add-on the bpy wheel ships in
    addons_core), enabled as a default add-on (`retarget_rigs.enable_rigify` says why)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    enable_rigify()
    bpy.ops.object.armature_human_metarig_add()
    assert bpy.ops.pose.rigify_generate() == {'FINISHED'}
    rig = bpy.data.objects["rig"]
    assert rig.type == 'ARMATURE' and len(rig.data.bones) > 500
    path = tmp_path_factory.mktemp("rigify") / "rig.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return path


def _open(path):
    bpy.ops.wm.open_mainfile(filepath=str(path))
    rig = bpy.data.objects["rig"]
    bpy.data.objects.remove(bpy.data.objects["metarig"])
    return rig


def _source(showcase):
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, showcase.frames
    scene.render.fps, scene.render.fps_base = int(showcase.fps), 1.0  # real-time baking keys every frame
    source = new_armature(bpy.context, showcase.skeleton, "CMU")
    bake_take(scene, source, showcase, frame_start=1, ball=False)
    return source


def _def_pose(rig, frames):
    """World heads, and the toe tips (tails), of the DEF limb bones as Blender evaluates the rig."""
    names = [f"{b}.{s}" for s in SIDES for b in DEF_LIMBS.values()]
    matrices = sample_pose(bpy.context.scene, rig, names, frames)
    heads = {n: matrices[:, j, :3, 3] for j, n in enumerate(names)}
    tips = {s: matrices[:, names.index(f"DEF-toe.{s}"), :3, 3]
            + matrices[:, names.index(f"DEF-toe.{s}"), :3, 1] * rig.data.bones[f"DEF-toe.{s}"].length
            for s in SIDES}
    return heads, tips


def _angle_deg(u, v):
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.sum(u * v, axis=-1)))


def test_rigify_rig_from_the_wheel_has_the_fk_switches(rigify_blend):
    rig = _open(rigify_blend)
    pose = rig.pose.bones
    for s in SIDES:
        for parent in ("thigh_parent", "upper_arm_parent"):
            assert {"IK_FK", "FK_limb_follow"} <= set(pose[f"{parent}.{s}"].keys())
        # ORG bones follow the FK control at IK_FK 1 (the IK copy's influence is 1 - IK_FK).
        assert [c.subtarget for c in pose[f"ORG-thigh.{s}"].constraints] == [f"thigh_fk.{s}", f"thigh_ik.{s}"]
    assert {"neck_follow", "head_follow"} <= set(pose["torso"].keys())
    from addon.blender.jobs.preview import follow_bone

    assert follow_bone(rig) == "torso"  # the preview camera follows the torso, not the root that stays


def test_take_on_the_fk_controls_moves_the_deform_bones_as_the_source(rigify_blend, showcase):
    """The rig object moved, turned and scaled: the bones point the source's way in the world all the same."""
    rig = _open(rigify_blend)
    rig.location, rig.rotation_euler, rig.scale = (1.0, 2.0, 0.0), (0.0, 0.0, np.radians(90.0)), (1.1, 1.1, 1.1)
    source = _source(showcase)
    bpy.context.view_layer.objects.active = rig
    rig.courtside_retarget.source = source
    assert bpy.ops.courtside.retarget_auto_map() == {'FINISHED'}
    rows = {r.chain: r.bones for r in rig.courtside_retarget.rows}
    assert (rows["hips"], rows["spine"], rows["left_upper_leg"], rows["right_hand"]) == \
        ("torso", "spine_fk.001, spine_fk.002, spine_fk.003", "thigh_fk.L", "hand_fk.R")
    rig.courtside_retarget.use_ik = False  # the rotation transfer alone: directions equal the source's
    assert bpy.ops.courtside.retarget_take() == {'FINISHED'}
    strip = baked_strips(rig)[0]
    keyed = {fc.data_path.split('"')[1] for fc in _fcurves(strip.action) if fc.data_path.startswith("pose.bones")}
    assert keyed == set(rigify_controls(rig.data.bones.keys()).keyed) | \
        {f"{p}.{s}" for p in ("thigh_parent", "upper_arm_parent") for s in SIDES}
    switch = {fc.data_path: fc.evaluate(strip.frame_start) for fc in _fcurves(strip.action) if '"]["' in fc.data_path}
    assert switch['pose.bones["thigh_parent.L"]["IK_FK"]'] == 1.0 and switch['pose.bones["torso"]["head_follow"]'] == 1.0

    frames = strip.frame_start + np.arange(showcase.frames)
    heads, _ = _def_pose(rig, frames)
    src = showcase.world()[1]
    for s, side in SIDES.items():
        for a, b in BONES:
            u = src[:, showcase.skeleton.index(side + SOURCE_LIMBS[b])] - src[:, showcase.skeleton.index(side + SOURCE_LIMBS[a])]
            v = heads[f"{DEF_LIMBS[b]}.{s}"] - heads[f"{DEF_LIMBS[a]}.{s}"]
            if a != "foot":
                assert _angle_deg(u, v).max() < 0.01, (s, a)
        # The feet turn from their rest as the source's (a foot of another shape: its bone's direction is not
        # the source's, its sole tilts as the source's): the floor's normal at rest, turned as the foot turned.
        m = sample_pose(bpy.context.scene, rig, [f"DEF-foot.{s}"], frames)[:, 0, :3, :3]
        sole = m @ np.linalg.inv(np.array(rig.data.bones[f"DEF-foot.{s}"].matrix_local)[:3, :3]) @ [0.0, 0.0, 1.0]
        w_src = showcase.world()[0][:, showcase.skeleton.index(side + SOURCE_LIMBS["foot"])]
        up = quat.rotate(w_src, np.broadcast_to([0.0, 0.0, 1.0], (showcase.frames, 3)))
        assert _angle_deg(up, sole).max() < 0.01, s


def test_contacts_survive_on_the_deform_bones(rigify_blend, showcase):
    rig = _open(rigify_blend)
    scene = bpy.context.scene
    take = showcase  # with its ball (the source armature's bake leaves it out)
    result, baked = retarget_onto(scene, take, rig, frame_start=1)
    # The core's retarget onto the ORG bones is what was baked; the pins and palms are its own.
    expected = retarget(take, proxy_skeleton(rig, rigify_controls(rig.data.bones.keys())),
                        rigify_controls(rig.data.bones.keys()).proxy)
    np.testing.assert_allclose(result.foot_goals, expected.foot_goals, atol=1e-12, equal_nan=True)
    frames = baked.frame_start + np.arange(take.frames)
    _, tips = _def_pose(rig, frames)
    planted = np.isfinite(result.foot_goals[..., 0])
    assert planted.sum() > 50
    for k, s in enumerate(SIDES):
        miss = np.linalg.norm(tips[s] - result.foot_goals[:, k], axis=-1)[planted[:, k]]
        assert miss.max() < 0.02  # planted toe tips within 2 cm of their contact positions
    held = np.isfinite(result.palm_goals[..., 0])
    assert held.sum() > 10
    for k, s in enumerate(SIDES):
        if not held[:, k].any():
            continue
        palm = _palm(rig, s, frames, result.leg_ratio)
        ball_miss = np.linalg.norm(result.take.ball - palm - result.ball_offsets[:, k], axis=-1)[held[:, k]]
        assert ball_miss.max() < 0.03, s  # the held ball within 3 cm of the palm contact point


def _palm(rig, s, frames, ratio):
    """The palm centre on the evaluated DEF hand: HAND_OFFSET (times the leg ratio) along it (core.retarget's
    palm: along the ORG hand, whose head and tail the DEF hand shares)."""
    m = sample_pose(bpy.context.scene, rig, [f"DEF-hand.{s}"], frames)[:, 0]
    return m[:, :3, 3] + ratio * HAND_OFFSET * m[:, :3, 1] / np.linalg.norm(m[:, :3, 1], axis=-1, keepdims=True)


def test_a_rig_without_a_control_is_refused_and_keeps_its_animation(rigify_blend, showcase):
    rig = _open(rigify_blend)
    source = _source(showcase)
    rig.data.bones["shin_fk.R"].name = "shin_ctrl.R"
    rig.keyframe_insert("location", frame=1)
    action = rig.animation_data.action
    before = (len(bpy.data.actions), len(_fcurves(action)))
    bpy.context.view_layer.objects.active = rig
    rig.courtside_retarget.source = source
    with pytest.raises(RuntimeError, match="lacks the FK controls for right_lower_leg"):
        bpy.ops.courtside.retarget_take()
    assert rig.animation_data.action == action and (len(bpy.data.actions), len(_fcurves(action))) == before
    assert not rig.animation_data.nla_tracks


def _fcurves(action):
    from addon.blender.data import anim

    container = anim.channelbag(action)
    return list(container.fcurves) if container is not None else []


def test_courtside_retarget_bakes_onto_a_generated_rig_in_a_blend(rigify_blend, tmp_path):
    """`courtside retarget --target rig.blend --out FILE.blend` bakes onto the controls (Blender in its own
    process); `--out FILE.bvh` (the core transfer onto the whole rig) is refused with the reason."""
    import subprocess
    import sys
    from pathlib import Path

    from courtside.cli import main

    repo = Path(__file__).resolve().parents[1]
    show = tmp_path / "show.bvh"
    assert main(["synthesize", "--controls", "showcase", "--seconds", "2", "--out", str(show), "--quiet"]) == 0

    def run(out):
        return subprocess.run([sys.executable, "-m", "courtside", "retarget", "--take", str(show), "--target",
                               str(rigify_blend), "--armature", "rig", "--out", str(out)], cwd=repo,
                              capture_output=True, text=True, timeout=300)

    refused = run(tmp_path / "out.bvh")
    assert refused.returncode == 1 and "generated Rigify rig" in refused.stderr and not (tmp_path / "out.bvh").exists()
    baked = tmp_path / "baked.blend"
    done = run(baked)
    assert done.returncode == 0 and "baked onto 'rig'" in done.stdout, done.stderr[-2000:]
    check = subprocess.run([sys.executable, "-c", f"""
import bpy
bpy.ops.wm.open_mainfile(filepath={str(baked)!r})
rig = bpy.data.objects["rig"]
strip = rig.animation_data.nla_tracks[0].strips[0]
bpy.context.scene.frame_set(int(strip.frame_start) + 20)
print("IK_FK", rig.pose.bones["thigh_parent.L"]["IK_FK"], rig.pose.bones["upper_arm_parent.R"]["IK_FK"])
shin, fk = rig.pose.bones["DEF-shin.L"], rig.pose.bones["shin_fk.L"]
print("FOLLOWS", (shin.head - fk.head).length < 1e-4, fk.rotation_quaternion.angle > 1e-3)
"""], capture_output=True, text=True, timeout=300)
    assert "IK_FK 1.0 1.0" in check.stdout and "FOLLOWS True True" in check.stdout, check.stdout[-2000:] + check.stderr[-2000:]
