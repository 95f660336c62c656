"""Spin stage: the spin trigger turns the character itself.

`control` keeps the spin's angle and speed from the trigger (held: it turns; released: it finishes
the revolution, slowing into it); `follow_travel` lets the travel velocity held in the world follow
the stick; `turn_root` turns each spinning character rigidly by this frame's spin, about its
planted foot when slow or its root when moving.
"""
from __future__ import annotations

import math

import numpy as np

from ..features import FRAME_S
from .encode import CONTROL, NOW, PAST, POSTURE
from .vectors import clip, length, smoothstep, wrap, yaw_vec

SPIN_DEADZONE = 0.05  # trigger values below this are no spin
MIN_FINISH_SPEED = 0.1  # a released spin finishes at no less than this fraction of the spin rate


def control(st, spin, s) -> None:
    """The spin's angle (`spin_offset`) and angular speed from the spin trigger: held, it turns
    at `spin * spin_rate` (ramping in over `spin_ramp_s`); released, it finishes the revolution in
    the spin's direction, slowing into it. Leaves this frame's turn in `spin_step`."""
    n = len(st.root_pos)
    spinning = np.abs(spin) > SPIN_DEADZONE
    remaining = st.spin_goal - st.spin_offset
    finishing = ~spinning & (np.abs(remaining) > 1e-9)
    rise, fall = FRAME_S / max(s.spin_ramp_s, 1e-6), FRAME_S / max(s.spin_blend_out_s, 1e-6)
    if not (spinning.any() or finishing.any()):  # no spin (most frames): what the general case ends with
        st.spin_offset, st.spin_goal, st.spin_speed = np.zeros(n), np.zeros(n), np.zeros(n)
        st.spin_step = np.zeros(n)
        st.spin_weight = clip(st.spin_weight - fall, 0.0, 1.0)
        return
    direction = np.sign(np.where(spinning, spin, remaining))
    accel = s.spin_rate / max(s.spin_ramp_s, 1e-6)
    # Finishing: the speed that stops at the goal under the ramp's deceleration (never below 10 %).
    stopping = np.maximum(np.sqrt(2.0 * accel * np.abs(remaining)), MIN_FINISH_SPEED * s.spin_rate)
    want = np.where(spinning, spin * s.spin_rate,
                    np.where(finishing, direction * np.minimum(s.spin_rate, stopping), 0.0))
    st.spin_speed = st.spin_speed + clip(want - st.spin_speed, -accel * FRAME_S, accel * FRAME_S)
    step = st.spin_speed * FRAME_S
    # Released: never past the goal (the next whole revolution in the spin's direction).
    step = np.where(finishing, np.where(direction > 0, clip(step, 0.0, remaining),
                                        clip(step, remaining, 0.0)), step)
    step = np.where(spinning | finishing, step, 0.0)
    st.spin_offset = st.spin_offset + step
    goal = np.where(direction > 0, np.ceil(st.spin_offset / (2 * np.pi) - 1e-9),
                    np.floor(st.spin_offset / (2 * np.pi) + 1e-9)) * 2 * np.pi
    st.spin_goal = np.where(spinning, goal, st.spin_goal)
    done = ~spinning & (np.abs(st.spin_goal - st.spin_offset) <= 1e-9)
    st.spin_offset = np.where(done, 0.0, st.spin_offset)
    st.spin_goal = np.where(done, 0.0, st.spin_goal)
    st.spin_speed = np.where(done, 0.0, st.spin_speed)
    st.spin_step = step
    active = np.abs(step) > 0
    starting = active & (st.spin_weight == 0)
    if starting.any():  # the travel velocity at the start is held (the network's current one)
        st.spin_velocity[starting] = st.traj[starting, NOW, CONTROL.velocity]
        st.pivot_side[starting] = -1
    st.spin_weight = clip(st.spin_weight + np.where(active, rise, -fall), 0.0, 1.0)


def follow_travel(st, target_velocity, s) -> None:
    """The travel velocity a spin keeps in the world follows the stick's target slowly."""
    spinning = st.spin_weight > 0
    if spinning.any():
        k = 1.0 - math.exp(-FRAME_S / max(s.spin_velocity_tau_s, 1e-6))
        st.spin_velocity[spinning] += (target_velocity[spinning] - st.spin_velocity[spinning]) * k


def turn_root(st, rig, s, shared: bool, has_ball) -> None:
    """Turn each spinning character rigidly by this frame's spin: about its planted foot when slow
    (`spin_pivot_speed`), about the root when moving; root, facing, posture, a held ball, the past
    facings and (pivoting) the foot locks go round together, so in the root frame the body and its
    facing history are unchanged and the world trajectory (positions, velocities) turns the other
    way: the network keeps its posture and its travel."""
    n = len(st.root_pos)
    step = st.spin_step
    turning = np.abs(step) > 0
    st.pivot_weight = np.zeros(n)
    if not turning.any():
        return
    # The pivot foot: kept while it stays locked; else the spin's side (left for a left spin), else the other.
    keep = (st.pivot_side >= 0) & st.locked[np.arange(n), np.maximum(st.pivot_side, 0)]
    first = np.where(step > 0, 0, 1)
    choice = np.where(st.locked[np.arange(n), first], first,
                      np.where(st.locked[np.arange(n), 1 - first], 1 - first, -1))
    st.pivot_side = np.where(turning, np.where(keep, st.pivot_side, choice), st.pivot_side)
    foot = st.lock_pos[np.arange(n), np.maximum(st.pivot_side, 0)]
    # A foot (far) away from the root is no pivot: the body would swing round it.
    near = length(foot[:, :2] - st.root_pos[:, :2]) < s.spin_pivot_reach_m
    st.pivot_side = np.where(near, st.pivot_side, -1)
    on_foot = st.pivot_side >= 0
    speed = length(st.spin_velocity)
    st.pivot_weight = np.where(turning & on_foot, 1.0 - smoothstep(speed / max(s.spin_pivot_speed, 1e-6)),
                                  0.0)
    pivot = st.root_pos + (foot - st.root_pos) * st.pivot_weight[:, None]
    pivot[:, 2] = 0.0
    c, si = np.cos(step), np.sin(step)

    def about(points, rows, shift=True):  # turn (rows, ..., 3) points about the pivot (vectors: shift=False)
        p = pivot[rows].reshape((-1,) + (1,) * (points.ndim - 2) + (3,)) if shift else 0.0
        cc = c[rows].reshape((-1,) + (1,) * (points.ndim - 2))
        ss = si[rows].reshape((-1,) + (1,) * (points.ndim - 2))
        d = points - p
        out = np.array(points)
        out[..., 0] = cc * d[..., 0] - ss * d[..., 1]
        out[..., 1] = ss * d[..., 0] + cc * d[..., 1]
        if shift:
            out[..., :2] += p[..., :2]
        return out

    rows = np.flatnonzero(turning)
    st.root_pos[rows] = about(st.root_pos[rows], rows)
    st.root_yaw[rows] = wrap(st.root_yaw[rows] + step[rows])
    st.posture[rows, :, POSTURE.position] = about(st.posture[rows, :, POSTURE.position], rows)
    for axis in (POSTURE.forward, POSTURE.up, POSTURE.velocity):
        st.posture[rows, :, axis] = about(st.posture[rows, :, axis], rows, shift=False)
    pivots = rows[st.pivot_weight[rows] > 0]  # pivoting: the locks go round (the pivot's stays)
    if len(pivots):
        st.lock_pos[pivots] = about(st.lock_pos[pivots], pivots)
    st.traj[rows, NOW, CONTROL.position] = st.root_pos[rows, :2]
    # The past facings go round too: the network, which never saw a turn this fast, sees none (its
    # past positions and velocities stay where they were in the world).
    facings = np.concatenate([st.traj[rows, :NOW, CONTROL.direction], np.zeros((len(rows), NOW, 1))], axis=-1)
    st.traj[rows, :NOW, CONTROL.direction] = about(facings, rows, shift=False)[..., :2]
    st.traj[rows, NOW, CONTROL.direction] = yaw_vec(st.root_yaw[rows])
    for i in rows:  # a ball the character holds goes round with it
        if not has_ball[i]:
            continue
        ball_rows = slice(None) if shared else [i]
        sel = np.full(len(st.ball_pos[ball_rows]), i)
        for a, shift in ((st.ball_pos, True), (st.ball_vel, False)):
            a[ball_rows] = about(a[ball_rows], sel, shift)
        st.ball_hist[ball_rows, PAST] = st.ball_pos[ball_rows]
        st.ball_vel_hist[ball_rows, PAST] = st.ball_vel[ball_rows]

