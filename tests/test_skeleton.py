"""Forward kinematics against a 4x4 matrix chain built with scipy."""
import numpy as np
from scipy.spatial.transform import Rotation

from addon.core import quat
from addon.core.skeleton import Skeleton, forward_kinematics


def reference_fk(parents, rotations, translations):
    frames, joints = rotations.shape[:2]
    out = np.zeros((frames, joints, 3))
    for f in range(frames):
        world = []
        for j, p in enumerate(parents):
            m = np.eye(4)
            m[:3, :3] = Rotation.from_quat(np.roll(rotations[f, j], -1)).as_matrix()
            m[:3, 3] = translations[f, j]
            world.append(m if p < 0 else world[p] @ m)
            out[f, j] = world[j][:3, 3]
    return out


def test_fk_matches_matrix_chain():
    rng = np.random.default_rng(1)
    parents = np.array([-1, 0, 1, 2, 1, 4, -1, 6])  # two roots, branching
    rotations = np.roll(Rotation.random(5 * 8, random_state=2).as_quat(), 1, axis=-1).reshape(5, 8, 4)
    translations = rng.normal(size=(5, 8, 3))
    _, positions = forward_kinematics(parents, rotations, translations)
    np.testing.assert_allclose(positions, reference_fk(parents, rotations, translations), atol=1e-12)


def test_skeleton_rest_subset_and_signature():
    sk = Skeleton(["a", "b", "c"], [-1, 0, 1], [[0, 0, 1], [0, 1, 0], [1, 0, 0]])
    np.testing.assert_allclose(sk.rest_positions(), [[0, 0, 1], [0, 1, 1], [1, 1, 1]])
    sub = sk.subset([0, 1])
    assert sub.names == ("a", "b") and list(sub.parents) == [-1, 0]
    assert sk.signature() == Skeleton(["a", "b", "c"], [-1, 0, 1], sk.offsets).signature()
    assert sk.signature() != sk.scaled(2).signature()
    q = quat.from_axis_angle(np.array([1.0, 0, 0]), np.pi / 2)
    np.testing.assert_allclose(sk.rotated(q).offsets[0], [0, -1, 0], atol=1e-12)
