"""Small maths on batched arrays (N, ..., 2 / 3 / 4) for the run-time stages: turns on the floor,
unit vectors, rotation matrices. Written without numpy's convenience wrappers, whose argument
handling costs more than the maths on these small arrays; every function gives the wrapped
function's values bit for bit."""
from __future__ import annotations

import numpy as np

from .. import quat


def _cs(facing, ndim):
    shape = (len(facing),) + (1,) * (ndim - 2)
    return facing[:, 0].reshape(shape), facing[:, 1].reshape(shape)


def to_local(facing, v):
    """World vectors (N, ..., >=2) into the frames whose x axis is facing (N, 2) (xy turned, rest kept)."""
    c, s = _cs(facing, v.ndim)
    out = np.array(v, dtype=float)
    out[..., 0] = c * v[..., 0] + s * v[..., 1]
    out[..., 1] = -s * v[..., 0] + c * v[..., 1]
    return out


def to_world(facing, v):
    """The inverse of `to_local`."""
    c, s = _cs(facing, v.ndim)
    out = np.array(v, dtype=float)
    out[..., 0] = c * v[..., 0] - s * v[..., 1]
    out[..., 1] = s * v[..., 0] + c * v[..., 1]
    return out


def clip(x, low, high):
    """np.clip(x, low, high) (its very definition: min(max(x, low), high))."""
    return np.minimum(np.maximum(x, low), high)


def length(v: np.ndarray, keepdims: bool = False) -> np.ndarray:
    """np.linalg.norm(v, axis=-1) for real arrays (the same reduction, bit for bit)."""
    return np.sqrt(np.add.reduce(v * v, axis=-1, keepdims=keepdims))


def unit(v, eps=1e-9):
    return v / np.maximum(length(v, True), eps)


def cross(a, b):
    """np.cross for (..., 3) arrays."""
    # (np.broadcast_shapes costs more than the products here: only called when the shapes differ)
    out = np.empty(a.shape if a.shape == b.shape else np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def yaw_vec(yaw):
    """Unit floor directions (..., 2) of yaw angles (counter-clockwise from +x)."""
    out = np.empty(np.shape(yaw) + (2,))
    np.cos(yaw, out=out[..., 0])
    np.sin(yaw, out=out[..., 1])
    return out


def wrap(a):
    """Angles into [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def smoothstep(x):
    x = clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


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
    """quat.to_matrix, bit for bit, in few numpy calls."""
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
