"""Skinned meshes and linear-blend skinning on arrays: the body the preview shows and the USD export binds.

A `SkinnedMesh` is rest points, polygons (USD's faceVertexCounts / faceVertexIndices layout, so
triangles and a user's n-gons travel the same way) and a fixed number of joint influences per
point (indices into a skeleton's joints, weights summing to 1).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import quat

MAX_INFLUENCES = 4  # what game engines and UsdSkel's common consumers skin with


@dataclass(frozen=True, eq=False)
class SkinnedMesh:
    """points (V, 3) rest positions in the skeleton's rest frame; face_counts (F,) corners per
    polygon; face_indices (sum of counts,) point indices; joint_indices / joint_weights (V, K)
    influences (unused slots: weight 0). parts: name -> (first point, end point), for the
    mannequin's parts (empty for a user's mesh)."""

    name: str
    points: np.ndarray
    face_counts: np.ndarray
    face_indices: np.ndarray
    joint_indices: np.ndarray
    joint_weights: np.ndarray
    parts: dict = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "points", np.asarray(self.points, dtype=np.float64).reshape(-1, 3))
        object.__setattr__(self, "face_counts", np.asarray(self.face_counts, dtype=np.int64))
        object.__setattr__(self, "face_indices", np.asarray(self.face_indices, dtype=np.int64))
        object.__setattr__(self, "joint_indices", np.asarray(self.joint_indices, dtype=np.int64))
        object.__setattr__(self, "joint_weights", np.asarray(self.joint_weights, dtype=np.float64))
        if self.joint_indices.shape != self.joint_weights.shape or len(self.joint_indices) != len(self.points):
            raise ValueError("joint indices and weights need one row of the same width per point")
        if int(self.face_counts.sum()) != len(self.face_indices):
            raise ValueError("face_indices must hold as many corners as face_counts add up to")

    @property
    def influences(self) -> int:
        return self.joint_indices.shape[1]


def strongest_influences(indices: np.ndarray, weights: np.ndarray, count: int = MAX_INFLUENCES):
    """The `count` largest weights per point (V, N) -> (V, count), renormalised to sum to 1; a
    point without any weight keeps all of it on its first index."""
    indices, weights = np.asarray(indices, dtype=np.int64), np.asarray(weights, dtype=np.float64)
    if indices.shape[1] < count:
        pad = count - indices.shape[1]
        indices = np.pad(indices, ((0, 0), (0, pad)))
        weights = np.pad(weights, ((0, 0), (0, pad)))
    order = np.argsort(-weights, axis=1, kind="stable")[:, :count]
    indices = np.take_along_axis(indices, order, axis=1)
    weights = np.take_along_axis(weights, order, axis=1)
    total = weights.sum(axis=1, keepdims=True)
    empty = total[:, 0] <= 0.0
    weights[empty] = 0.0
    weights[empty, 0] = 1.0
    return indices, weights / np.where(total > 0.0, total, 1.0)


def linear_blend_skinning(mesh: SkinnedMesh, rest_rotations, rest_positions, rotations, positions) -> np.ndarray:
    """Posed points (..., V, 3): each rest point carried by its joints' moves from rest to pose,
    blended by weight. rest_* are (J, 4) / (J, 3) world rest transforms, rotations / positions
    (..., J, 4) / (..., J, 3) the posed world ones (`core.skeleton.forward_kinematics`)."""
    rotations, positions = np.asarray(rotations, dtype=np.float64), np.asarray(positions, dtype=np.float64)
    # The move of joint j: x -> R_j R0_j^-1 (x - p0_j) + p_j.
    delta = quat.multiply(rotations, quat.conjugate(np.asarray(rest_rotations, dtype=np.float64)))
    local = mesh.points[:, None, :] - np.asarray(rest_positions)[mesh.joint_indices]  # (V, K, 3)
    moved = quat.rotate(delta[..., mesh.joint_indices, :], local) + positions[..., mesh.joint_indices, :]
    return np.einsum("...vkc,vk->...vc", moved, mesh.joint_weights)


__all__ = ["SkinnedMesh", "MAX_INFLUENCES", "strongest_influences", "linear_blend_skinning"]
