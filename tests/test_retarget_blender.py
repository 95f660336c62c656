"""The Retarget Take operator: an imported CMU clip moved onto a rolled, Unreal-named armature and baked
there (an Action and a Courtside strip), equal to core.retarget's result as Blender plays it; a target
without legs is refused and keeps its animation as it was; bone map presets round trip through the rows."""
from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

pytestmark = pytest.mark.blender

from addon.blender.data import takes as take_data  # noqa: E402
from addon.blender.jobs.retarget import target_skeleton  # noqa: E402
from addon.blender.ops import retarget_ops  # noqa: E402
from addon.core.retarget import retarget  # noqa: E402

from blender_fixtures import armature, library, registered  # noqa: E402,F401
from retarget_rigs import unreal_rig  # noqa: E402


def _armature_from(skeleton, name, roll=0.3):
    arm = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, arm)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    heads = skeleton.rest_positions()
    for i, (n, p) in enumerate(zip(skeleton.names, skeleton.parents)):
        bone = arm.edit_bones.new(n)
        bone.head, bone.tail, bone.roll = heads[i], heads[i] + np.array([0.0, 0.05, 0.02]), roll * i
        if p >= 0:
            bone.parent = arm.edit_bones[skeleton.names[p]]
    bpy.ops.object.mode_set(mode="OBJECT")
    return obj


def test_retarget_take_bakes_what_core_computes(armature):
    source = armature
    target = _armature_from(unreal_rig(), "Mannequin")
    target.courtside_retarget.source = source
    assert bpy.ops.courtside.retarget_auto_map() == {'FINISHED'}
    rows = {r.chain: r.bones for r in target.courtside_retarget.rows}
    assert rows["spine"] == "spine_01, spine_02, spine_03, spine_04, spine_05" and rows["hips"] == "pelvis"
    assert bpy.ops.courtside.retarget_take() == {'FINISHED'}
    strips = take_data.baked_strips(target)
    assert len(strips) == 1 and strips[0].action is not None
    baked = take_data.take_from_armature(bpy.context.scene, target, strips[0])
    expected = retarget(take_data.take_from_armature(bpy.context.scene, source), target_skeleton(target)).take
    assert baked.frames == expected.frames
    # The body as core computes it; the root bone carries the ground projection of the pelvis's motion
    # (root motion): on the floor under the pelvis, turned about the up axis only.
    names = [baked.skeleton.index(n) for n in expected.skeleton.names if n != "root"]
    body = [expected.skeleton.index(n) for n in expected.skeleton.names if n != "root"]
    np.testing.assert_allclose(baked.world()[1][:, names], expected.world()[1][:, body], atol=1e-4)
    w, p = baked.world()
    root = baked.skeleton.index("root")
    np.testing.assert_allclose(p[:, root, 2], 0.0, atol=1e-4)
    np.testing.assert_allclose(p[:, root, :2], expected.world()[1][:, expected.skeleton.index("pelvis"), :2],
                               atol=1e-4)
    np.testing.assert_allclose(w[:, root, 1:3], 0.0, atol=1e-5)  # the root's rest has identity rotation
    assert np.ptp(2 * np.arctan2(w[:, root, 3], w[:, root, 0])) > 1e-3  # and it turns


def test_preview_camera_follows_the_hips_not_a_still_root(armature, tmp_path):
    """A rig whose root stays where it is (the retarget baked without root motion): the contact sheet's
    camera follows its pelvis, the bone with the hips role."""
    from addon.blender.jobs.bake import bake_take
    from addon.blender.jobs.preview import CAMERA_NAME, _view_direction, follow_bone, render_contact_sheet

    scene = bpy.context.scene
    target = _armature_from(unreal_rig(), "Mannequin")
    take = retarget(take_data.take_from_armature(scene, armature), target_skeleton(target)).take
    bake_take(scene, target, take, frame_start=1)  # the root bone at rest, the pelvis travelling
    assert follow_bone(target) == "pelvis"
    assert follow_bone(armature) == next(b.name for b in armature.data.bones if b.parent is None)  # CMU's hips
    frame = take.frames - 1
    render_contact_sheet(scene, target, tmp_path / "sheet.png", [frame], fps=take.fps, cell=(32, 40))
    pos = take.world()[1][frame]
    pelvis, root = pos[take.skeleton.index("pelvis")], pos[take.skeleton.index("root")]
    assert np.linalg.norm(pelvis[:2] - root[:2]) > 0.2  # the root stayed behind
    np.testing.assert_allclose(bpy.data.objects[CAMERA_NAME].location,
                               np.array([pelvis[0], pelvis[1], 0.8]) - 10.0 * _view_direction(), atol=1e-3)


def test_retarget_onto_rigify_human_metarig(armature):
    """Rigify's own human metarig (from the add-on the bpy wheel ships): spine.NNN torso, .L/.R limbs,
    rolled bones, face and finger bones left out of the map."""
    from retarget_rigs import enable_rigify

    enable_rigify()
    bpy.ops.object.armature_human_metarig_add()
    target = bpy.context.active_object
    assert target.type == 'ARMATURE' and "spine.006" in target.data.bones
    target.courtside_retarget.source = armature
    bpy.ops.courtside.retarget_auto_map()
    rows = {r.chain: r.bones for r in target.courtside_retarget.rows}
    assert (rows["hips"], rows["neck"], rows["left_lower_leg"]) == ("spine", "spine.004, spine.005", "shin.L")
    assert bpy.ops.courtside.retarget_take() == {'FINISHED'}
    baked = take_data.take_from_armature(bpy.context.scene, target, take_data.baked_strips(target)[0])
    expected = retarget(take_data.take_from_armature(bpy.context.scene, armature), target_skeleton(target)).take
    names = [baked.skeleton.index(n) for n in expected.skeleton.names]
    np.testing.assert_allclose(baked.world()[1][:, names], expected.world()[1], atol=1e-4)


def test_a_target_without_legs_is_refused_and_left_untouched(armature):
    from addon.core.skeleton import Skeleton

    torso = Skeleton(["Hips", "Spine", "Head", "LeftArm", "LeftForeArm", "LeftHand"], [-1, 0, 1, 1, 3, 4],
                     [[0, 0, 1], [0, 0, 0.3], [0, 0, 0.3], [0.2, 0, 0], [0, 0, -0.3], [0, 0, -0.25]])
    target = _armature_from(torso, "Torso")
    target.courtside_retarget.source = armature
    actions = len(bpy.data.actions)
    with pytest.raises(RuntimeError, match="not a humanoid.*left_upper_leg"):
        bpy.ops.courtside.retarget_take()
    assert target.animation_data is None and len(bpy.data.actions) == actions


def test_bone_map_rows_round_trip_through_a_preset(armature, tmp_path):
    target = _armature_from(unreal_rig(), "Mannequin")
    bpy.ops.courtside.retarget_auto_map()
    target.courtside_retarget.rows[0].bones = "root"  # a per-row override: the hips
    target.courtside_retarget.map_name = "mannequin"
    assert bpy.ops.courtside.retarget_save_map(directory=str(tmp_path)) == {'FINISHED'}
    bpy.ops.courtside.retarget_auto_map()
    assert bpy.ops.courtside.retarget_load_map(filepath=str(tmp_path / "mannequin.json")) == {'FINISHED'}
    assert retarget_ops.bone_map_of(target).chains["hips"] == ["root"]
