"""Quaternion and transform maths on batched arrays.

Quaternions are (..., 4) arrays in (w, x, y, z) order (Blender's order), unit length, and act on
column vectors: rotate(q, v) = q v q*. Every function broadcasts over leading dimensions, so the
same code serves one pose, a clip (frames, joints) or a training batch.
"""
from __future__ import annotations

import numpy as np

_AXES = {"X": 0, "Y": 1, "Z": 2}


def identity(shape=()) -> np.ndarray:
    q = np.zeros(tuple(shape) + (4,))
    q[..., 0] = 1.0
    return q


def normalize(q: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    q = np.asarray(q)
    if q.dtype.kind != "f":
        q = q.astype(float)
    # np.linalg.norm(q, axis=-1, keepdims=True) is this reduction, with more overhead
    return q / np.maximum(np.sqrt(np.add.reduce(q * q, axis=-1, keepdims=True)), eps)


def conjugate(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


inverse = conjugate  # for unit quaternions


# multiply(): each component ((t0 + t1) + t2) + t3 of signed products a_i b_j, gathered from the
# outer product in one pass: the same operations as the written-out Hamilton product (bit for bit:
# negating is exact, x + (-y) == x - y), in ~8 numpy calls instead of ~40.
_MUL_TERMS = np.array([[0, 5, 10, 15], [1, 4, 11, 14], [2, 7, 8, 13], [3, 6, 9, 12]])  # 4 i + j: a_i b_j
_MUL_SIGNS = np.array([[1.0, -1.0, -1.0, -1.0], [1.0, 1.0, 1.0, -1.0], [1.0, -1.0, 1.0, 1.0],
                       [1.0, 1.0, -1.0, 1.0]])


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b (apply b, then a)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype != np.float64 or b.dtype != np.float64:  # other precisions: computed in theirs, as written out
        return _multiply_written_out(a, b)
    lead = a.shape[:-1] if a.shape == b.shape else np.broadcast_shapes(a.shape[:-1], b.shape[:-1])
    p = (a[..., :, None] * b[..., None, :]).reshape(lead + (16,))
    t = p[..., _MUL_TERMS] * _MUL_SIGNS  # (..., 4 components, 4 terms)
    out = np.empty(lead + (4,))  # C order whatever the gather's layout
    np.add(t[..., 0], t[..., 1], out=out)
    out += t[..., 2]
    out += t[..., 3]
    return out


def _multiply_written_out(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = aw * bw - ax * bx - ay * by - az * bz
    out[..., 1] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 2] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 3] = aw * bz + ax * by - ay * bx + az * bw
    return out


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by q (..., 4)."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    axis = np.asarray(axis, dtype=float)
    angle = np.asarray(angle, dtype=float)[..., None]
    # (np.linalg.norm(axis, axis=-1, keepdims=True): the same reduction, with less overhead)
    axis = axis / np.maximum(np.sqrt(np.add.reduce(axis * axis, axis=-1, keepdims=True)), 1e-12)
    return np.concatenate([np.cos(angle / 2), axis * np.sin(angle / 2)], axis=-1)


def from_euler(angles: np.ndarray, order: str) -> np.ndarray:
    """Quaternions from Euler angles in radians, (..., 3), one column per letter of `order`.

    `order` lists the axes as a BVH CHANNELS line does ("ZYX" for Zrotation Yrotation Xrotation):
    the rotation is R = R_order[0] @ R_order[1] @ R_order[2], i.e. the last axis applies first.
    """
    angles = np.asarray(angles, dtype=float)
    q = None
    for i, letter in enumerate(order.upper()):
        half = 0.5 * angles[..., i]
        qi = np.zeros(half.shape + (4,))
        qi[..., 0] = np.cos(half)
        qi[..., 1 + _AXES[letter]] = np.sin(half)
        q = qi if q is None else multiply(q, qi)
    return q


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from unit quaternions."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


# from_matrix(): the four candidate rows, each entry ((t0 + t1) + t2) + t3 of signed entries of m,
# 1 or 0 (indices 10 and 11 below), gathered in one pass: the same sums as the formulas written out
# (adding a 0 and negating are exact), in a handful of numpy calls instead of ~40.
_FM_TERMS = np.array([
    [[10, 0, 4, 8], [7, 5, 11, 11], [2, 6, 11, 11], [3, 1, 11, 11]],
    [[7, 5, 11, 11], [10, 0, 4, 8], [1, 3, 11, 11], [2, 6, 11, 11]],
    [[2, 6, 11, 11], [1, 3, 11, 11], [10, 0, 4, 8], [5, 7, 11, 11]],
    [[3, 1, 11, 11], [2, 6, 11, 11], [5, 7, 11, 11], [10, 0, 4, 8]],
])  # (4 candidates, 4 entries, 4 terms): indices into m.ravel() + [unused, 1, 0]
_FM_SIGNS = np.array([
    [[1, 1, 1, 1], [1, -1, 1, 1], [1, -1, 1, 1], [1, -1, 1, 1]],
    [[1, -1, 1, 1], [1, 1, -1, -1], [1, 1, 1, 1], [1, 1, 1, 1]],
    [[1, -1, 1, 1], [1, 1, 1, 1], [1, -1, 1, -1], [1, 1, 1, 1]],
    [[1, -1, 1, 1], [1, 1, 1, 1], [1, 1, 1, 1], [1, -1, -1, 1]],
], dtype=float)


def from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternions (w >= 0) from rotation matrices (..., 3, 3), robust for every angle."""
    m = np.asarray(m, dtype=float)
    lead = m.shape[:-2]
    ext = np.empty(lead + (12,))
    ext[..., :9] = m.reshape(lead + (9,))
    ext[..., 9:] = (0.0, 1.0, 0.0)
    t = ext[..., _FM_TERMS] * _FM_SIGNS  # (..., 4, 4, 4)
    # Four candidate formulas (rows); use the one with the largest (best conditioned) denominator,
    # candidate k's own entry k: 1 +- m00 +- m11 +- m22.
    cand = ((t[..., 0] + t[..., 1]) + t[..., 2]) + t[..., 3]  # (..., 4, 4)
    diag = cand.reshape(lead + (16,))[..., ::5]
    best = np.argmax(diag, axis=-1).ravel()
    # (what np.take_along_axis picks, by a plain fancy index: a fraction of its overhead)
    q = cand.reshape(-1, 4, 4)[np.arange(best.size), best].reshape(lead + (4,))
    q = normalize(q)
    return np.where(q[..., :1] < 0, -q, q)


def make_continuous(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip signs along `axis` (time) so consecutive quaternions lie in one hemisphere.

    q and -q are the same rotation, but F-curves and interpolation need the nearest one.
    """
    q = np.moveaxis(np.array(q, dtype=float), axis, 0)
    if len(q) > 1:
        dots = np.sum(q[1:] * q[:-1], axis=-1)
        flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
        q[1:] *= flips[..., None]
    return np.moveaxis(q, 0, axis)


def slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical interpolation along the shorter arc; t broadcasts against (...)."""
    t = np.asarray(t, dtype=float)[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-6
    safe = np.where(near, 1.0, sin_theta)
    wa = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    wb = np.where(near, t, np.sin(t * theta) / safe)
    return normalize(wa * a + wb * b)


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle (radians) of a^-1 b."""
    dot = np.abs(np.sum(a * b, axis=-1))
    return 2.0 * np.arccos(np.clip(dot, -1.0, 1.0))
