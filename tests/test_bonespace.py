"""Bone-space poses against forward kinematics with explicit rest frames (an independent path)."""
import numpy as np
from scipy.spatial.transform import Rotation

from addon.core.bonespace import clip_from_basis, pose_basis, root_translations, split_transform
from addon.core.skeleton import Skeleton
from addon.core.skeleton import forward_kinematics, local_from_world


def random_quats(shape, seed):
    return np.roll(Rotation.random(int(np.prod(shape)), random_state=seed).as_quat(), 1, axis=-1).reshape(*shape, 4)


def blender_world(parents, rest_rot, rest_head, basis_rot, basis_loc, world):
    """Armature pose as Blender composes it: P_j = P_parent M_parent^-1 M_j B_j, as 4x4 matrices."""
    w_rot, w_scale, w_loc = world
    frames, joints = basis_rot.shape[:2]
    out = np.zeros((frames, joints, 3))

    def mat(q, t, s=1.0):
        m = np.eye(4)
        m[:3, :3] = Rotation.from_quat(np.roll(q, -1)).as_matrix() * s
        m[:3, 3] = t
        return m

    obj = mat(w_rot, w_loc, w_scale)
    for f in range(frames):
        pose = []
        for j, p in enumerate(parents):
            rest_j = mat(rest_rot[j], rest_head[j])
            b = mat(basis_rot[f, j], basis_loc[f, j])
            pose.append(rest_j @ b if p < 0 else pose[p] @ np.linalg.inv(mat(rest_rot[p], rest_head[p])) @ rest_j @ b)
            out[f, j] = (obj @ pose[j])[:3, 3]
    return out


def test_pose_basis_reproduces_clip_world_positions():
    rng = np.random.default_rng(3)
    parents = np.array([-1, 0, 1, 2, 1, 4])
    offsets = rng.normal(size=(6, 3)) * 0.3
    rotations = random_quats((4, 6), 1)
    translations = np.broadcast_to(offsets, (4, 6, 3)).copy()
    translations[:, 0] = rng.normal(size=(4, 3))
    rest_head = np.zeros((6, 3))
    for j, p in enumerate(parents):
        rest_head[j] = offsets[j] + (rest_head[p] if p >= 0 else 0)
    rest_rot = random_quats((6,), 2)  # arbitrary bone orientations (roll, pointing)
    world = (random_quats((1,), 5)[0], 1.0, np.array([0.5, -1.0, 2.0]))  # the armature object's transform
    basis_rot, basis_loc = pose_basis(parents, rotations, translations, rest_rot, rest_head, world)
    _, expected = forward_kinematics(parents, rotations, translations)  # the clip is in world space
    np.testing.assert_allclose(blender_world(parents, rest_rot, rest_head, basis_rot, basis_loc, world), expected,
                               atol=1e-9)


def test_local_from_world_inverts_fk():
    parents = np.array([-1, 0, 1, 1, -1])
    rotations = random_quats((3, 5), 4)
    translations = np.random.default_rng(0).normal(size=(3, 5, 3))
    g_rot, g_pos = forward_kinematics(parents, rotations, translations)
    rot, trans = local_from_world(parents, g_rot, g_pos)
    np.testing.assert_allclose(trans, translations, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(rot * rotations, axis=-1)), 1.0, atol=1e-12)


def test_clip_from_basis_inverts_pose_basis():
    rng = np.random.default_rng(7)
    parents = np.array([-1, 0, 1, 2, 1, 4, -1])
    rotations = random_quats((5, 7), 11)
    translations = rng.normal(size=(5, 7, 3))
    rest_head = rng.normal(size=(7, 3))
    rest_rot = random_quats((7,), 12)
    world = (random_quats((1,), 13)[0], 1.7, np.array([2.0, -0.5, 0.25]))
    basis_rot, basis_loc = pose_basis(parents, rotations, translations, rest_rot, rest_head, world)
    back_rot, back_trans = clip_from_basis(parents, basis_rot, basis_loc, rest_rot, rest_head, world)
    np.testing.assert_allclose(back_trans, translations, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(back_rot * rotations, axis=-1)), 1.0, atol=1e-12)


def test_split_transform_of_a_scaled_rotation():
    q = random_quats((1,), 21)[0]
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_quat(np.roll(q, -1)).as_matrix() * 2.5
    matrix[:3, 3] = [1.0, 2.0, 3.0]
    rot, scale, loc = split_transform(matrix)
    assert abs(abs(float(np.dot(rot, q))) - 1.0) < 1e-12
    assert abs(scale - 2.5) < 1e-12
    np.testing.assert_array_equal(loc, [1.0, 2.0, 3.0])


def test_root_translations_replace_only_the_roots():
    skeleton = Skeleton(["a", "b", "c"], [-1, 0, 1], np.arange(9.0).reshape(3, 3))
    roots = np.array([[10.0, 11.0, 12.0], [20.0, 21.0, 22.0]])  # two frames
    out = root_translations(skeleton, roots)
    np.testing.assert_array_equal(out[:, 0], roots)
    np.testing.assert_array_equal(out[:, 1:], np.broadcast_to(skeleton.offsets[1:], (2, 2, 3)))
