"""Steal stage (shared ball): a defender pressing steal with the ball in reach of a shoulder
reaches for it with the nearer hand, the arm's two-bone IK guiding the palm to the ball."""
from __future__ import annotations

import numpy as np

from .. import quat
from ..features import FRAME_S
from .foot_ik import apply_two_bone, two_bone_ik
from .rig import HAND_OFFSET
from .vectors import clip, length, matrix, unit

PRESSED = 0.5  # a button value above this is pressed


def control(st, rig, s, steal, has_ball) -> None:
    """Shared ball: a character without the ball pressing steal with the ball in reach of a
    shoulder reaches for it with the nearer hand (the arm IK's weight blends in)."""
    n = len(st.root_pos)
    ball = st.ball_pos[0]  # the one ball (every row holds it)
    shoulders = np.full((n, 2, 3), np.inf)
    for side, chain in enumerate(rig.arms):
        if chain is not None:
            shoulders[:, side] = st.g_pos[:, chain[0]]
    flat = length(shoulders[..., :2] - ball[:2])  # (N, 2)
    nearer = np.argmin(flat, axis=1)
    reach = flat[np.arange(n), nearer] < s.steal_reach_m
    st.steal_block = np.maximum(st.steal_block - FRAME_S, 0.0)
    want = (np.asarray(steal) > PRESSED) & reach & ~has_ball & (st.steal_block <= 0)
    fresh = want & (st.steal_weight == 0)
    st.steal_side = np.where(fresh, nearer, st.steal_side)
    rise, fall = FRAME_S / max(s.steal_blend_in_s, 1e-6), FRAME_S / max(s.steal_blend_out_s, 1e-6)
    st.steal_weight = clip(st.steal_weight + np.where(want, rise, -fall), 0.0, 1.0)


def reach_for_ball(st, rig, s, g_rot, g_pos) -> bool:
    """The steal: the stealing hand's palm is guided to the ball's surface (the ball where it will
    be this frame), by the steal weight; the hand keeps its world rotation."""
    active = st.steal_weight > 0
    if not active.any():
        return False
    ball = st.ball_pos + st.ball_vel * FRAME_S
    changed = False
    left = np.stack([-np.sin(st.root_yaw), np.cos(st.root_yaw), np.zeros(len(g_rot))], axis=-1)
    for side, chain in enumerate(rig.arms):
        rows = active & (st.steal_side == side)
        if chain is None or rig.hands[side] is None or not rows.any():
            continue
        upper, middle, hand = chain
        palm_offset = HAND_OFFSET * (matrix(g_rot[:, rig.hands[side]]) @ rig.hand_dir[side])
        shoulder, wrist = g_pos[:, upper], g_pos[:, hand]
        surface = ball - s.ball_radius * unit(ball - shoulder)
        goal = wrist + (surface - palm_offset - wrist) * st.steal_weight[:, None]
        elbow, swing = two_bone_ik(shoulder, g_pos[:, middle], wrist, goal, left)
        elbow = np.where(rows[:, None], elbow, quat.identity())
        swing = np.where(rows[:, None], swing, quat.identity())
        apply_two_bone(g_rot, upper, middle, elbow, swing)
        changed = True
    return changed

