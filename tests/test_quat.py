"""Quaternion maths against scipy's Rotation (an independent implementation)."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from addon.core import quat

rng = np.random.default_rng(7)


def to_scipy(q):
    return Rotation.from_quat(np.roll(q.reshape(-1, 4), -1, axis=-1))  # scipy: (x, y, z, w)


def from_scipy(r):
    return np.roll(r.as_quat(), 1, axis=-1)


def random_quats(n):
    return from_scipy(Rotation.random(n, random_state=3))


@pytest.mark.parametrize("order", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])
def test_from_euler_matches_scipy_intrinsic(order):
    angles = rng.uniform(-180, 180, size=(50, 3))
    ours = quat.to_matrix(quat.from_euler(np.radians(angles), order))
    ref = Rotation.from_euler(order, angles, degrees=True).as_matrix()  # upper case = intrinsic
    np.testing.assert_allclose(ours, ref, atol=1e-12)


def test_from_euler_two_axes():
    angles = rng.uniform(-90, 90, size=(10, 2))
    ours = quat.to_matrix(quat.from_euler(np.radians(angles), "ZX"))
    np.testing.assert_allclose(ours, Rotation.from_euler("ZX", angles, degrees=True).as_matrix(), atol=1e-12)


def test_multiply_and_rotate_match_scipy():
    a, b = random_quats(100), random_quats(100)[::-1].copy()
    v = rng.normal(size=(100, 3))
    np.testing.assert_allclose(quat.to_matrix(quat.multiply(a, b)), (to_scipy(a) * to_scipy(b)).as_matrix(),
                               atol=1e-12)
    np.testing.assert_allclose(quat.rotate(a, v), to_scipy(a).apply(v), atol=1e-12)
    np.testing.assert_allclose(quat.rotate(quat.conjugate(a), quat.rotate(a, v)), v, atol=1e-12)


def test_matrix_round_trip_including_half_turns():
    q = np.concatenate([random_quats(200), [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [1, 0, 0, 0]]])
    m = to_scipy(q).as_matrix()
    np.testing.assert_allclose(quat.to_matrix(q), m, atol=1e-12)
    back = quat.from_matrix(m)
    np.testing.assert_allclose(np.abs(np.sum(back * q, axis=-1)), 1.0, atol=1e-10)  # same up to sign


def test_slerp_matches_scipy():
    a, b = random_quats(2)
    t = np.linspace(0, 1, 11)
    ref = Slerp([0, 1], to_scipy(np.stack([a, b])))(t).as_matrix()
    ours = quat.to_matrix(quat.slerp(np.broadcast_to(a, (11, 4)), np.broadcast_to(b, (11, 4)), t))
    np.testing.assert_allclose(ours, ref, atol=1e-10)


def test_make_continuous_removes_sign_flips_only():
    q = random_quats(1)[0]
    seq = np.stack([q, -q, q, -q, -q])
    out = quat.make_continuous(seq)
    assert np.all(np.sum(out[1:] * out[:-1], axis=-1) > 0)
    np.testing.assert_allclose(quat.to_matrix(out), quat.to_matrix(seq), atol=1e-12)


def test_angle_between_analytic():
    a = quat.from_axis_angle(np.array([0, 0, 1.0]), 0.3)
    b = quat.from_axis_angle(np.array([0, 0, 1.0]), 1.0)
    assert quat.angle_between(a, b) == pytest.approx(0.7)
