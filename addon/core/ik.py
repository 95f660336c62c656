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
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross for (..., 3) arrays, without its axis bookkeeping (several times faster on small arrays)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def matrix(q: np.ndarray) -> np.ndarray:
    """quat.to_matrix written out into one array (the hot paths call it often on small arrays)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - w * z)
    m[..., 0, 2] = 2 * (x * z + w * y)
    m[..., 1, 0] = 2 * (x * y + w * z)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - w * x)
    m[..., 2, 0] = 2 * (x * z - w * y)
    m[..., 2, 1] = 2 * (y * z + w * x)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest-arc unit quaternions turning directions u onto v, (..., 4)."""
    u, v = _unit(u), _unit(v)
    dot = np.sum(u * v, axis=-1, keepdims=True)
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
    l_ab = np.linalg.norm(b - a, axis=-1)
    l_bc = np.linalg.norm(c - b, axis=-1)
    reach = np.clip(np.linalg.norm(target - a, axis=-1), 1e-6, max_extension * (l_ab + l_bc))
    reach = np.maximum(reach, np.abs(l_ab - l_bc) + 1e-6)
    ba, bc = _unit(a - b), _unit(c - b)
    angle_now = np.arccos(np.clip(np.sum(ba * bc, axis=-1), -1.0, 1.0))
    cos_want = (l_ab ** 2 + l_bc ** 2 - reach ** 2) / np.maximum(2 * l_ab * l_bc, 1e-12)
    angle_want = np.arccos(np.clip(cos_want, -1.0, 1.0))
    axis = cross(ba, bc)
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    # Straight chain: bend about the given axis (about the chain's own axis a positive angle opens it).
    axis = np.where(norm > 1e-6, axis / np.maximum(norm, 1e-12), _unit(np.asarray(bend_axis, dtype=float)))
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


__all__ = ["two_bone_ik", "rotation_between", "apply_two_bone", "cross", "matrix"]
