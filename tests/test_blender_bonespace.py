"""core.bonespace against Blender's own result: the pose-basis inverse, a Skeleton from an armature's rest and
clip rotations from sampled pose matrices, on an armature with arbitrary bone rolls and a turned, scaled and
moved object (Blender composes the pose; core must agree with it)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

import bpy  # noqa: E402

import addon  # noqa: E402
from addon.blender.data import armature as sampler  # noqa: E402
from addon.blender.data.convert import edit_mode  # noqa: E402
from addon.core import quat  # noqa: E402
from addon.core.bonespace import clip_from_basis, locals_from_pose, rotation_of  # noqa: E402
from addon.core.skeleton import forward_kinematics  # noqa: E402

pytestmark = pytest.mark.blender

NAMES = ["root", "spine", "head", "arm", "hand", "leg"]
PARENTS = [-1, 0, 1, 1, 3, 0]
SCALE = 1.3  # uniform, as pose_basis assumes
ATOL = 1e-5  # Blender keeps float32 matrices


@pytest.fixture(scope="module", autouse=True)
def registered():
    if not hasattr(bpy.types.Scene, "courtside"):
        addon.register()


@pytest.fixture()
def rig():
    """An armature whose bones point anywhere and roll anyhow, on an object turned, scaled and moved."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    rng = np.random.default_rng(5)
    data = bpy.data.armatures.new("Rig")
    obj = bpy.data.objects.new("Rig", data)
    bpy.context.scene.collection.objects.link(obj)
    heads = np.zeros((len(NAMES), 3))
    with edit_mode(bpy.context, obj) as edit_bones:
        bones = []
        for j, (name, parent) in enumerate(zip(NAMES, PARENTS)):
            bone = edit_bones.new(name)
            heads[j] = (heads[parent] if parent >= 0 else 0.0) + rng.normal(size=3) * 0.4
            bone.head = heads[j].tolist()
            bone.tail = (heads[j] + rng.normal(size=3) * 0.3).tolist()
            bone.roll = float(rng.uniform(-np.pi, np.pi))
            if parent >= 0:
                bone.parent = bones[parent]
            bones.append(bone)
    obj.rotation_mode = 'QUATERNION'
    obj.rotation_quaternion = quat.normalize(rng.normal(size=4)).tolist()
    obj.scale = (SCALE, SCALE, SCALE)
    obj.location = (0.7, -1.2, 0.4)
    bpy.context.view_layer.update()
    return obj


def _pose(obj, rng):
    """Random keyed values on every bone; Blender's evaluated world matrices of the bones."""
    basis_rot = quat.normalize(rng.normal(size=(1, len(NAMES), 4)))
    basis_loc = rng.normal(size=(1, len(NAMES), 3)) * 0.1
    for j, name in enumerate(NAMES):
        bone = obj.pose.bones[name]
        bone.rotation_mode = 'QUATERNION'
        bone.rotation_quaternion = basis_rot[0, j].tolist()
        bone.location = basis_loc[0, j].tolist()
    bpy.context.view_layer.update()
    world = np.array(obj.matrix_world)
    matrices = np.array([world @ np.array(obj.pose.bones[n].matrix) for n in NAMES])
    return basis_rot, basis_loc, matrices


def test_clip_from_basis_is_what_blender_poses(rig):
    basis_rot, basis_loc, matrices = _pose(rig, np.random.default_rng(1))
    rest = sampler.armature_rest(rig, NAMES)
    rotations, translations = clip_from_basis(PARENTS, basis_rot, basis_loc, rest.rotations, rest.heads, rest.world)
    g_rot, g_pos = forward_kinematics(np.array(PARENTS), rotations, translations)
    np.testing.assert_allclose(g_pos[0], matrices[:, :3, 3], atol=ATOL)  # Blender's bone heads in the world
    # A bone's world orientation is the clip's world rotation applied to its world rest orientation.
    expected = quat.multiply(g_rot[0], rotation_of(sampler.rest_world(rig, NAMES)))
    blender = quat.from_matrix(matrices[:, :3, :3] / SCALE)
    np.testing.assert_allclose(np.abs(np.sum(expected * blender, axis=-1)), 1.0, atol=ATOL)


def test_locals_from_pose_match_the_basis_inverse(rig):
    basis_rot, basis_loc, matrices = _pose(rig, np.random.default_rng(2))
    rest = sampler.armature_rest(rig, NAMES)
    rotations, translations = clip_from_basis(PARENTS, basis_rot, basis_loc, rest.rotations, rest.heads, rest.world)
    sampled_rot, sampled_trans = locals_from_pose(PARENTS, matrices[None], sampler.rest_world(rig, NAMES))
    np.testing.assert_allclose(sampled_trans, translations, atol=ATOL)
    np.testing.assert_allclose(np.abs(np.sum(sampled_rot * rotations, axis=-1)), 1.0, atol=ATOL)


def test_armature_skeleton_rest_is_blenders_rest_in_the_world(rig):
    skeleton = sampler.armature_skeleton(rig, NAMES)
    world = np.array(rig.matrix_world)
    heads = np.array([(world @ np.append(rig.data.bones[n].head_local, 1.0))[:3] for n in NAMES])
    # Offsets in the world's orientation and scale; the object's translation is the motion's, not the rest's.
    np.testing.assert_allclose(skeleton.rest_positions() + world[:3, 3], heads, atol=ATOL)
    assert list(skeleton.parents) == PARENTS
    for j in (2, 4, 5):  # the leaves: End Sites at their tails
        tail = (world @ np.append(rig.data.bones[NAMES[j]].tail_local, 1.0))[:3]
        np.testing.assert_allclose(heads[j] + skeleton.tails[j], tail, atol=ATOL)
    assert np.isnan(skeleton.tails[[0, 1, 3]]).all()
