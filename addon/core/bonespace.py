"""Bone-space poses: the keyed values that make a rig with arbitrary rest orientations move like a clip.

Blender (and USD, FBX, game engines) pose a bone relative to its rest frame, while a Clip holds
rotations relative to the parent's frame with identity rest rotations (BVH semantics). Converting
needs no forward kinematics: the parent's pose cancels out, see `pose_basis` and its inverse
`clip_from_basis`. `skeleton_from_rest` and `locals_from_pose` turn an armature's rest and sampled
bone matrices (read by `blender.data.armature`) into a Skeleton and clip rotations.
"""
from __future__ import annotations

import numpy as np

from . import quat
from .skeleton import Skeleton, local_from_world


def pose_basis(parents, rotations, translations, rest_rot, rest_head, world=None):
    """Bone-local pose (quaternions (F, J, 4), locations (F, J, 3)) that reproduces a clip's local
    `rotations` and `translations` on bones with rest (rest_rot, rest_head) in armature space, the
    armature object's transform being `world` = (rotation, uniform scale, translation).

    With S_j = world rotation @ R_j (bone j's rest orientation in the world) the parent's pose
    cancels out, so no forward kinematics is needed:
        rotation B_j = S_j^-1 L_j S_j
        location b_j = S_j^-1 t_j / scale - R_j^-1 (h_j - h_parent)     (roots: t_j - world translation, h_j)
    For an armature built from the clip (world identity, h_j - h_parent = offset_j) this is
    B = R^T L R and b = R^T (t - offset).
    """
    w_rot, w_scale, w_loc = world if world is not None else (quat.identity(), 1.0, np.zeros(3))
    parents = np.asarray(parents)
    is_root = parents < 0
    rest_offsets = rest_head - np.where(is_root[:, None], 0.0, rest_head[np.maximum(parents, 0)])
    frame = quat.multiply(w_rot, rest_rot)  # S_j
    frame_inv = quat.conjugate(frame)
    basis_rot = quat.make_continuous(quat.normalize(quat.multiply(quat.multiply(frame_inv, rotations), frame)))
    local_t = np.where(is_root[:, None], translations - w_loc, translations)
    basis_loc = quat.rotate(frame_inv, local_t) / w_scale - quat.rotate(quat.conjugate(rest_rot), rest_offsets)
    return basis_rot, basis_loc




def clip_from_basis(parents, basis_rot, basis_loc, rest_rot, rest_head, world=None):
    """The inverse of `pose_basis`: the clip's local rotations (F, J, 4) and translations (F, J, 3)
    that bone-local pose values (basis_rot, basis_loc) give on bones with rest (rest_rot, rest_head)
    in armature space, the armature object's transform being `world` = (rotation, uniform scale,
    translation):
        rotation L_j = S_j B_j S_j^-1
        translation t_j = scale S_j (b_j + R_j^-1 (h_j - h_parent))     (roots: + world translation)
    """
    w_rot, w_scale, w_loc = world if world is not None else (quat.identity(), 1.0, np.zeros(3))
    parents = np.asarray(parents)
    is_root = parents < 0
    rest_offsets = rest_head - np.where(is_root[:, None], 0.0, rest_head[np.maximum(parents, 0)])
    frame = quat.multiply(w_rot, rest_rot)  # S_j, as in pose_basis
    rotations = quat.multiply(quat.multiply(frame, quat.normalize(basis_rot)), quat.conjugate(frame))
    local_t = w_scale * quat.rotate(frame, basis_loc + quat.rotate(quat.conjugate(rest_rot), rest_offsets))
    translations = np.where(is_root[:, None], local_t + w_loc, local_t)
    return quat.make_continuous(quat.normalize(rotations)), translations


def rotation_of(matrices: np.ndarray) -> np.ndarray:
    """Unit quaternions of the rotation part of (..., 4, 4) or (..., 3, 3) matrices with scale."""
    m = np.asarray(matrices)[..., :3, :3]
    return quat.from_matrix(m / np.linalg.norm(m, axis=-2, keepdims=True))


def split_transform(matrix) -> tuple[np.ndarray, float, np.ndarray]:
    """(rotation quaternion, uniform scale, translation) of a 4x4 object matrix (the `world` of
    `pose_basis`); the scale is the cube root of the determinant, 1 for a degenerate matrix."""
    world = np.array(matrix, dtype=np.float64)
    scale = float(np.cbrt(abs(np.linalg.det(world[:3, :3])))) or 1.0
    return rotation_of(world), scale, world[:3, 3]


def locals_from_pose(parents, pose_world: np.ndarray, rest_world: np.ndarray):
    """Clip local rotations and translations from sampled bone matrices in the world, (F, J, 4, 4),
    and the bones' rest matrices in the world, (J, 4, 4): a bone's clip rotation is how far its pose
    turned from its rest orientation; rotations are made continuous over the frames."""
    g_rot = quat.multiply(rotation_of(pose_world), quat.conjugate(rotation_of(rest_world)))
    rotations, translations = local_from_world(parents, g_rot, pose_world[..., :3, 3])
    return quat.make_continuous(rotations), translations


def skeleton_from_rest(names, parents, rest_heads, rest_tails, leaves, world) -> Skeleton:
    """The Skeleton (Clip conventions) of bones with armature-space rest heads and tails (J, 3) on an
    armature object with the 4x4 matrix `world`: offsets in the world's orientation and scale, roots
    measured from the object's origin (the object's translation is the motion's, not the rest's);
    End Sites at the tails of the `leaves` (J,) bool, the joints without a child among `names`."""
    linear = np.asarray(world, dtype=np.float64)[:3, :3]
    rest_heads = np.asarray(rest_heads, dtype=np.float64)
    heads = rest_heads @ linear.T
    parents = np.asarray(parents)
    offsets = heads - np.where(parents[:, None] >= 0, heads[np.maximum(parents, 0)], 0.0)
    tails = np.full_like(heads, np.nan)
    leaves = np.asarray(leaves, dtype=bool)
    tails[leaves] = (np.asarray(rest_tails, dtype=np.float64) - rest_heads)[leaves] @ linear.T
    return Skeleton(list(names), parents, offsets, tails)


def root_translations(skeleton: Skeleton, roots: np.ndarray) -> np.ndarray:
    """(..., J, 3) local translations of a pose that moves only its root: the skeleton's rest
    offsets, the root joints at `roots` (..., 3)."""
    offsets = np.broadcast_to(skeleton.offsets, roots.shape[:-1] + skeleton.offsets.shape).copy()
    offsets[..., skeleton.parents < 0, :] = roots[..., None, :]
    return offsets
