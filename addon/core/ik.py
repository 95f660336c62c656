"""Two-bone inverse kinematics on batched arrays (legs and arms), numpy only.

`two_bone_ik` takes the world positions of a chain's root a (hip / shoulder), middle b (knee /
elbow) and end c (ankle / wrist) and a target, and returns two world-space rotations: one about b
that bends the middle joint so that |c - a| becomes the (reachable) target distance, then one about
a that swings the whole chain onto the target. The chain's plane (where the knee points) is kept
except for that final shortest-arc swing.
"""
from __future__ import annotations

import numpy as np

from . import quat


def _unit(v: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    return v / np.maximum(length(v, True), eps)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross for (..., 3) arrays, without its axis bookkeeping (several times faster on small arrays)."""
    # (np.broadcast_shapes costs more than the products here: only called when the shapes differ)
    out = np.empty(a.shape if a.shape == b.shape else np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


# matrix(): the nine entries as (a +- b) of products of q's components, gathered from q's outer
# product in one pass: m_ij = offset_ij + scale_ij * (P[s_ij] + sign_ij * P[t_ij]), the same
# floating-point operations as 1 - 2 * (y*y + z*z), 2 * (x*y - w*z), ... (bit for bit), in ~8 numpy
# calls instead of ~45 (it runs ~10 times a frame on small arrays).
_M_PRODUCTS = np.array([[10, 6, 7, 6, 5, 11, 7, 11, 5],  # P[4 i + j] = q_i q_j, q = (w, x, y, z)
                        [15, 3, 2, 3, 15, 1, 2, 1, 10]])
_M_SIGN = np.array([1.0, -1.0, 1.0, 1.0, 1.0, -1.0, -1.0, 1.0, 1.0])
_M_SCALE = 2.0 * np.array([-1.0, 1.0, 1.0, 1.0, -1.0, 1.0, 1.0, 1.0, -1.0])
_M_OFFSET = np.eye(3).ravel()


def matrix(q: np.ndarray) -> np.ndarray:
    """quat.to_matrix, bit for bit, in few numpy calls (the hot paths call it often on small arrays)."""
    q = np.asarray(q)
    if q.dtype != np.float64:  # other precisions: computed in theirs, as written out
        return quat.to_matrix(q).astype(float)
    lead = q.shape[:-1]
    p = (q[..., :, None] * q[..., None, :]).reshape(lead + (16,))
    g = p[..., _M_PRODUCTS]  # (..., 2, 9)
    r = g[..., 0, :] + _M_SIGN * g[..., 1, :]  # (fancy indexing leaves this in a transposed layout)
    m = np.empty(lead + (9,))  # C order: einsum / matmul of a matrix sum in an order set by its strides
    np.multiply(_M_SCALE, r, out=m)
    m += _M_OFFSET
    return m.reshape(lead + (3, 3))


def length(v: np.ndarray, keepdims: bool = False) -> np.ndarray:
    """np.linalg.norm(v, axis=-1) for real arrays (the same reduction, bit for bit), without its checks."""
    return np.sqrt(np.add.reduce(v * v, axis=-1, keepdims=keepdims))


def rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest-arc unit quaternions turning directions u onto v, (..., 4)."""
    u, v = _unit(u), _unit(v)
    dot = np.add.reduce(u * v, axis=-1, keepdims=True)  # np.sum's reduction, without its wrapper
    axis = cross(u, v)
    q = np.concatenate([1.0 + dot, axis], axis=-1)
    # Opposite vectors: any axis perpendicular to u, half a turn.
    opposite = dot[..., 0] < -1.0 + 1e-9
    if np.any(opposite):
        helper = np.where(np.abs(u[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
        perp = _unit(cross(u, helper))
        q = np.where(opposite[..., None], np.concatenate([np.zeros_like(dot), perp], axis=-1), q)
    return quat.normalize(q)


def two_bone_ik(a, b, c, target, bend_axis, max_extension: float = 0.999):
    """World rotations (knee about b, hip about a), each (..., 4), putting c on `target`.

    a, b, c, target: (..., 3) world positions. bend_axis: (..., 3) world axis to bend the middle
    joint about when the chain is straight (its own plane is undefined then); a bend about it by a
    negative angle must fold the chain the natural way (for a leg facing +x: the lateral axis
    pointing to the character's right, -y). Targets beyond reach stretch the chain to
    `max_extension` of its length, never more.
    """
    a, b, c, target = (np.asarray(x, dtype=float) for x in (a, b, c, target))
    l_ab = length(b - a)
    l_bc = length(c - b)
    # (np.minimum(np.maximum(..)) is np.clip without its wrapper's overhead, the same values)
    reach = np.minimum(np.maximum(length(target - a), 1e-6), max_extension * (l_ab + l_bc))
    reach = np.maximum(reach, np.abs(l_ab - l_bc) + 1e-6)
    ba, bc = _unit(a - b), _unit(c - b)
    angle_now = np.arccos(np.minimum(np.maximum(np.add.reduce(ba * bc, axis=-1), -1.0), 1.0))
    cos_want = (l_ab ** 2 + l_bc ** 2 - reach ** 2) / np.maximum(2 * l_ab * l_bc, 1e-12)
    angle_want = np.arccos(np.minimum(np.maximum(cos_want, -1.0), 1.0))
    axis = cross(ba, bc)
    norm = length(axis, True)
    bent = norm > 1e-6
    if bent.all():  # the usual case: no straight chain
        axis = axis / np.maximum(norm, 1e-12)
    else:  # straight chain: bend about the given axis (about the chain's own axis a positive angle opens it)
        axis = np.where(bent, axis / np.maximum(norm, 1e-12), _unit(np.asarray(bend_axis, dtype=float)))
    knee = quat.from_axis_angle(axis, angle_want - angle_now)
    c_bent = b + (matrix(knee) @ (c - b)[..., None])[..., 0]
    hip = rotation_between(c_bent - a, target - a)
    return knee, hip


def apply_two_bone(g_rot: np.ndarray, upper, middle, knee: np.ndarray, hip: np.ndarray) -> None:
    """Update the world rotations (..., J, 4) of a chain in place: upper <- hip * upper,
    middle <- hip * knee * middle (the end joint and what hangs below keep their world rotation
    when the caller recomputes their locals). upper / middle: joint indices, or arrays of them
    (several chains at once, e.g. both legs) with knee / hip (..., chains, 4)."""
    g_rot[..., upper, :] = quat.multiply(hip, g_rot[..., upper, :])
    g_rot[..., middle, :] = quat.multiply(hip, quat.multiply(knee, g_rot[..., middle, :]))


__all__ = ["two_bone_ik", "rotation_between", "apply_two_bone", "cross", "matrix", "length"]
