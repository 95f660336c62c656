"""Bone-space poses: the keyed values that make a rig with arbitrary rest orientations move like a clip.

Blender (and USD, FBX, game engines) pose a bone relative to its rest frame, while a Clip holds
rotations relative to the parent's frame with identity rest rotations (BVH semantics). Converting
needs no forward kinematics: the parent's pose cancels out, see `pose_basis`.
"""
from __future__ import annotations

import numpy as np

from . import quat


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


