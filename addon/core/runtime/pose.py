"""Pose stage: posture rows -> world rotations and positions -> local rotations.

The posture bones take the rotation whose forward / up axes the network predicted; every other
bone keeps its local rotation (posed level by level under its parent); the legs and a stealing
arm are then bent by IK (`foot_ik`, `steal`), and the locals follow by inverse FK.
"""
from __future__ import annotations

import numpy as np

from .. import quat
from ..features import FRAME_S
from .encode import POSTURE
from .foot_ik import NO_HIP_NEED, lock_feet
from .rig import HAND_OFFSET, Rig
from .steal import reach_for_ball
from .foot_ik import apply_two_bone, two_bone_ik
from .vectors import clip, cross, matrix, smoothstep, unit


def rotations_from_axes(forward: np.ndarray, up: np.ndarray) -> np.ndarray:
    """World rotations (..., 4) whose bone axes motion_features.FORWARD_AXIS (-Y) and UP_AXIS (+Z)
    map onto the given world forward / up vectors (..., 3); up is kept, forward made orthogonal."""
    z = unit(up)
    y = -forward
    y = unit(y - np.add.reduce(y * z, axis=-1, keepdims=True) * z)  # (np.sum's reduction)
    m = np.empty(z.shape + (3,))  # columns x, y, z
    m[..., 1], m[..., 2] = y, z
    m[..., 0] = cross(y, z)
    return quat.from_matrix(m)


def pose(state, rig: Rig, settings) -> None:
    """Pose every character from its posture rows (and IK), into state.local_rot / g_rot / g_pos."""
    st, n = state, len(state.root_pos)
    g_rot = np.empty_like(st.local_rot)
    g_rot[:, rig.posture_index] = rotations_from_axes(st.posture[..., POSTURE.forward], st.posture[..., POSTURE.up])
    # Bones the network does not predict keep their local rotation.
    for joints, parents, has_root in rig.other_levels:
        local = st.local_rot[:, joints]
        child = quat.multiply(g_rot[:, np.maximum(parents, 0)], local)
        g_rot[:, joints] = np.where((parents < 0)[None, :, None], local, child) if has_root else child
    root = np.empty((n, 3))
    if rig.root_in_posture is not None:
        root[:] = st.posture[:, rig.root_in_posture, POSTURE.position]
    else:
        root[:] = st.root_pos + rig.skeleton.offsets[rig.root_joint]
    if settings.foot_ik:  # the hips lowered as far as the planted feet needed last frame
        root[:, 2] -= lower_hips(st, settings)
    g_pos = positions(rig, g_rot, root)
    if settings.foot_ik and lock_feet(st, rig, settings, g_rot, g_pos, foot_ends(rig, g_rot, g_pos)):
        g_pos = positions(rig, g_rot, root)
    if reach_for_ball(st, rig, settings, g_rot, g_pos):
        g_pos = positions(rig, g_rot, root)
    st.local_rot = locals_from_world(rig, g_rot)
    st.root_translation = root
    st.g_rot, st.g_pos = g_rot, g_pos


def lower_hips(st, settings) -> np.ndarray:
    """(N,) how far the hips go down this frame: towards the drop the planted feet needed last frame
    to reach the floor (`state.hip_need`, from `foot_ik.lock_feet`; none planted: back to 0), at most
    `max_hip_drop_m`, moving at most `hip_drop_speed`."""
    need = st.hip_need
    goal = np.where(need <= NO_HIP_NEED, 0.0, clip(st.hip_drop + need, 0.0, settings.max_hip_drop_m))
    step = settings.hip_drop_speed * FRAME_S
    st.hip_drop = st.hip_drop + clip(goal - st.hip_drop, -step, step)
    return st.hip_drop


def positions(rig: Rig, g_rot, root):
    """World joint positions (N, J, 3) from world rotations and the root translation (one pass:
    every joint's rest offset turned by its parent, summed along the path from the root)."""
    m = matrix(g_rot[:, rig.parent0])  # (N, J, 3, 3)
    step = np.einsum("njab,jb->nja", m, rig.skeleton.offsets)
    step[:, rig.root_joints] = 0.0
    step[:, rig.root_joint] = root
    return np.einsum("jk,nkd->njd", rig.ancestors, step)


def locals_from_world(rig: Rig, g_rot):
    local = quat.multiply(quat.conjugate(g_rot[:, rig.parent0]), g_rot)
    local[:, rig.root_joints] = g_rot[:, rig.root_joints]
    return quat.normalize(local)


def foot_ends(rig: Rig, g_rot, g_pos) -> np.ndarray:
    """(N, 2, 3) left and right foot ends: the toe joint's End Site (or the toe / foot joint)."""
    out = np.zeros((len(g_rot), 2, 3))
    j = rig.foot_joints
    if len(j):
        out[:, rig.foot_sides] = g_pos[:, j] + (matrix(g_rot[:, j]) @ rig.foot_tails)[..., 0]
    return out


def palms(rig: Rig, g_rot, g_pos) -> np.ndarray:
    """(N, 2, 3) palm centres (left, right), as the contact detector measures them."""
    out = np.zeros((len(g_rot), 2, 3))
    j = rig.palm_joints
    if len(j):
        # (HAND_OFFSET * matrix) @ direction, as before: the same rounding
        offset = (HAND_OFFSET * matrix(g_rot[:, j]) @ rig.palm_dirs)[..., 0]
        out[:, rig.palm_sides] = g_pos[:, j] + offset
    return out


def hands_to_ball(state, rig: Rig, settings) -> bool:
    """The hands holding the ball (`state.hand_grip`, set by the ball stage) are guided onto its
    surface by the arm's two-bone IK, by their grip (followed at most over `hand_ik_blend_s`, and by
    at most `hand_ik_max_m`, so an arm reaches over a few frames, never snaps; the hand keeps its
    world rotation), so a hand that moves the ball touches it.
    Returns whether an arm changed (state's pose updated)."""
    st = state
    rise = FRAME_S / max(settings.hand_ik_blend_s, 1e-6)
    st.hand_reach = clip(st.hand_reach + clip(st.hand_grip - st.hand_reach, -rise, rise), 0.0, 1.0)
    grip = smoothstep(st.hand_reach)
    if not grip.any():
        return False
    g_rot = st.g_rot.copy()
    g_pos = st.g_pos
    left = np.stack([-np.sin(st.root_yaw), np.cos(st.root_yaw), np.zeros(len(g_rot))], axis=-1)
    palm = palms(rig, g_rot, g_pos)
    changed = False
    for side, chain in enumerate(rig.arms):
        w = grip[:, side]
        if chain is None or rig.hands[side] is None or not (w > 0).any():
            continue
        upper, middle, hand = chain
        to_ball = st.ball_pos - palm[:, side]
        gap = np.linalg.norm(to_ball, axis=-1, keepdims=True)
        surface = st.ball_pos - settings.ball_radius * to_ball / np.maximum(gap, 1e-9)
        wrist = g_pos[:, hand]
        move = surface - palm[:, side]
        size = np.linalg.norm(move, axis=-1, keepdims=True)
        reach = np.where(st.picking_up, settings.shot_ik_max_m, settings.hand_ik_max_m)[:, None]
        move = move * np.minimum(1.0, reach / np.maximum(size, 1e-9))  # (the reach: no further)
        goal = wrist + move * w[:, None]
        elbow, swing = two_bone_ik(g_pos[:, upper], g_pos[:, middle], wrist, goal, left)
        rows = (w > 0)[:, None]
        apply_two_bone(g_rot, upper, middle, np.where(rows, elbow, quat.identity()),
                       np.where(rows, swing, quat.identity()))
        changed = True
    if changed:
        st.g_rot, st.g_pos = g_rot, positions(rig, g_rot, st.root_translation)
        st.local_rot = locals_from_world(rig, g_rot)
    return changed
