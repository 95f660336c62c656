"""Ball stage: the network's ball, shots, drops, catches, bounces and steals, for a character's
own ball and for one ball shared by all characters, through one path.

A held ball follows its holder's network ball (w * position / w), pulled onto the floor by the
predicted ball-floor contact; a shot releases it into a ballistic flight (`shot_velocity`); when
the network lets go it drops with its last velocity; a free ball bounces and rolls, and is caught
by a character predicting hand contact near it. Never below the floor (z >= radius) and never
inside a torso (a capsule from the hips to the neck). With a shared ball the others defend: a
stealing palm within the catch radius takes it, and it goes from that palm to the stealer's
network ball over `handover_s`.
"""
from __future__ import annotations

import math

import numpy as np

from ..ballsolve import GRAVITY

# The live shot: with no rim in the scene, a shoot press launches towards a free throw's rim
# (4.6 m ahead, 3.05 m up) at a 52 degree arc. The analysis of mocap no longer uses a rim: it takes
# the hands' own release velocity (docs/ball.md).
SHOT_TARGET = (4.6, 3.05)
SHOT_ANGLE_DEG = 52.0
from ..contacts import CONTACT_BONES
from ..features import FRAME_S
from .encode import BALL_OUTPUT, PAST, unweigh
from .pose import palms as palm_centres
from .state import NEVER_S, SharedBall
from .steal import PRESSED
from .vectors import clip, length, smoothstep, to_world, unit, yaw_vec

HAND_CONTACTS = [CONTACT_BONES.index("left_hand"), CONTACT_BONES.index("right_hand")]
BALL_FLOOR_CONTACT = CONTACT_BONES.index("ball")
SHOT_TAKEN_S = -1e9  # shoot_time after a shot: one shot per press
BOUNCE_FRICTION = 0.9  # of the horizontal speed kept at each bounce
ROLL_SPEED = 0.5  # m/s: a bounce slower than this stops bouncing; the ball rolls
ROLLING_RESISTANCE = 0.8  # 1/s: the share of a rolling ball's speed lost per second
FALLBACK_SHOT_SPEED = 7.0  # m/s, when no arc reaches the rim from the release point
STEAL_TAKES = 0.5  # steal weight from which a stealing palm can take the ball


def shot_velocity(start: np.ndarray, facing: np.ndarray, floor: float = 0.0, gravity: float = GRAVITY,
                  distance: float = SHOT_TARGET[0], rim: float = SHOT_TARGET[1], angle_deg: float = SHOT_ANGLE_DEG):
    """Release velocity (3,) of a set shot from `start` to a rim `distance` ahead along `facing`."""
    theta = math.radians(angle_deg)
    rise = rim - (float(start[2]) - floor)
    denom = 2 * math.cos(theta) ** 2 * (distance * math.tan(theta) - rise)
    speed = math.sqrt(gravity * distance ** 2 / denom) if denom > 0 else FALLBACK_SHOT_SPEED
    return np.array([*(np.asarray(facing) * speed * math.cos(theta)), speed * math.sin(theta)])


class _Frame:
    """What every ball of one frame reads: the network's balls, the palms, the hand contacts."""

    def __init__(self, st, rig, s, ball_out, facing):
        known, position, velocity = unweigh(ball_out[:, :BALL_OUTPUT.width], BALL_OUTPUT, s.ball_weight_min)
        self.net = known[:, 0]
        self.net_pos, self.net_vel = to_world(facing, position) + st.root_pos, to_world(facing, velocity)
        self.palms = palm_centres(rig, st.g_rot, st.g_pos)
        self.contact = st.contacts[:, HAND_CONTACTS] > s.contact_threshold
        self.facing = facing


def step_ball(st, rig, s, ball_out, facing, shoot, shared: SharedBall | None) -> None:
    """One frame of every ball, then the floor, the torsos and the ball histories."""
    st.shoot_time = np.where(shoot > PRESSED, st.shoot_time + FRAME_S, 0.0)
    st.since_release = st.since_release + FRAME_S
    frame = _Frame(st, rig, s, ball_out, facing)
    n = len(st.root_pos)
    if shared is None:  # a ball each
        for i in range(n):
            holder = _one_ball(st, s, frame, i, None if st.ball_free[i] else i, np.array([i]), None)
            st.ball_free[i] = holder is None
    else:
        owner = _one_ball(st, s, frame, 0, shared.owner, np.arange(n), shared)
        shared.owner = _steal(st, s, frame, owner, shared)
        for a in (st.ball_pos, st.ball_vel):
            a[1:] = a[0]
        st.ball_free[:] = shared.owner is None
    st.ball_pos[:, 2] = np.maximum(st.ball_pos[:, 2], s.floor + s.ball_radius)
    push_out_of_torso(st, rig, s, shared is not None)
    st.ball_hist[:, :PAST] = st.ball_hist[:, 1:]
    st.ball_hist[:, PAST] = st.ball_pos
    st.ball_vel_hist[:, :PAST] = st.ball_vel_hist[:, 1:]
    st.ball_vel_hist[:, PAST] = st.ball_vel


def _one_ball(st, s, frame: _Frame, row: int, holder, catchers: np.ndarray, shared: SharedBall | None):
    """Ball `row` for one frame, held by `holder` (None: free) and catchable by `catchers`; returns
    who holds it after."""
    if holder is not None:
        if _carry(st, s, frame, row, holder, shared):
            return holder
        st.since_release[catchers] = 0.0  # released: shot, or the network let go (it drops as it moved)
        if shared is not None:
            shared.handover_left = 0.0
    ballistic(st, s, row)
    if st.since_release[row] < s.catch_delay_s:
        return None
    near = length(frame.palms[catchers] - st.ball_pos[row])  # (C, 2)
    catching = frame.net[catchers] & np.any((near < s.catch_radius) & frame.contact[catchers], axis=-1)
    if not catching.any():
        return None
    catcher = int(catchers[np.argmin(np.where(catching, near.min(axis=-1), np.inf))])  # the nearest
    st.ball_pos[row], st.ball_vel[row] = frame.net_pos[catcher], frame.net_vel[catcher]
    return catcher


def _carry(st, s, frame: _Frame, row: int, holder: int, shared: SharedBall | None) -> bool:
    """A held ball for one frame; False when it leaves the hands (a shot, or the network let go)."""
    pos, vel = st.ball_pos[row], st.ball_vel[row]
    height = pos[2] - s.floor
    if st.shoot_time[holder] > 0 and (st.shoot_time[holder] >= s.shot_windup_s or
                                      (height >= s.shot_release_height and vel[2] > 0)):
        vel[:] = shot_velocity(pos, frame.facing[holder], s.floor, s.gravity)
        st.shoot_time[holder] = SHOT_TAKEN_S
        return False
    net = frame.net[holder]
    if shared is not None and shared.handover_left > 0:  # just stolen: from the stealer's palm to its network's ball
        shared.handover_left = max(shared.handover_left - FRAME_S, 0.0)
        held = frame.palms[holder, st.steal_side[holder]] + shared.handover_offset
        k = smoothstep(1.0 - shared.handover_left / max(s.handover_s, 1e-6)) if net else 0.0
        new = held + ((frame.net_pos[holder] if net else held) - held) * k
        vel[:] = (new - pos) / FRAME_S
        pos[:] = new
        return True
    if not net:
        return False
    pos[:], vel[:] = frame.net_pos[holder], frame.net_vel[holder]
    # Ball-floor snapping: the predicted ball-floor contact pulls the ball to the floor.
    snap = smoothstep(st.contacts[holder, BALL_FLOOR_CONTACT] / s.ball_contact_threshold)
    pos[2] += (s.floor + s.ball_radius - pos[2]) * snap
    return True


def _steal(st, s, frame: _Frame, owner, shared: SharedBall):
    """A stealing palm (not the owner's) within the catch radius of the shared ball takes it."""
    n = len(st.root_pos)
    stealers = (st.steal_weight >= STEAL_TAKES) & (np.arange(n) != (-1 if owner is None else owner))
    if not stealers.any():
        return owner
    pos = st.ball_pos[0]
    hands = frame.palms[np.arange(n), st.steal_side]
    gap = np.where(stealers, length(hands - pos), np.inf)
    if gap.min() >= s.catch_radius:
        return owner
    if owner is not None:
        st.steal_block[owner] = s.steal_cooldown_s
    owner = int(np.argmin(gap))
    shared.handover_left = s.handover_s
    shared.handover_offset = pos - hands[owner]
    st.shoot_time[owner] = 0.0
    st.since_release[:] = NEVER_S
    return owner


def ballistic(st, s, i: int) -> None:
    """Ball `i` in free flight for one frame: gravity, floor bounces, rolling."""
    floor = s.floor + s.ball_radius
    v = st.ball_vel[i]
    v[2] -= s.gravity * FRAME_S
    st.ball_pos[i] += v * FRAME_S
    if st.ball_pos[i, 2] < floor:
        st.ball_pos[i, 2] = floor + (floor - st.ball_pos[i, 2]) * s.restitution
        if v[2] < 0:
            v[2] = -v[2] * s.restitution
            v[:2] *= BOUNCE_FRICTION
        if abs(v[2]) < ROLL_SPEED:
            v[2] = 0.0
            st.ball_pos[i, 2] = floor
    if st.ball_pos[i, 2] <= floor + 1e-6 and v[2] == 0.0:
        v[:2] *= max(1.0 - ROLLING_RESISTANCE * FRAME_S, 0.0)


def push_out_of_torso(st, rig, s, shared: bool) -> None:
    """Every ball out of its character's torso (a shared ball: out of every torso in turn)."""
    if rig.neck is None or rig.root_in_posture is None:
        return
    a = st.g_pos[:, rig.root_joint]
    b = st.g_pos[:, rig.neck]
    if not shared:
        st.ball_pos[:] = _out_of_torso(s, st.ball_pos, a, b, st.root_yaw)
        return
    ball = st.ball_pos[:1].copy()
    for k in range(len(a)):
        ball = _out_of_torso(s, ball, a[k:k + 1], b[k:k + 1], st.root_yaw[k:k + 1])
    st.ball_pos[:] = ball


def _out_of_torso(s, ball, a, b, yaw):
    """Balls (M, 3) moved out of the capsules from a to b (M, 3) (the hips to the neck)."""
    ab = b - a
    t = clip(np.add.reduce((ball - a) * ab, axis=-1) / np.maximum(np.add.reduce(ab * ab, axis=-1), 1e-9), 0, 1)
    closest = a + t[:, None] * ab
    d = ball - closest
    dist = length(d)
    need = s.torso_radius + s.ball_radius
    inside = dist < need
    if not inside.any():
        return ball
    # On the axis itself: out of the front of the body, square to the axis.
    fwd = np.concatenate([yaw_vec(yaw), np.zeros((len(yaw), 1))], axis=-1)
    axis = unit(ab)
    fwd = unit(fwd - np.sum(fwd * axis, axis=-1, keepdims=True) * axis)
    direction = np.where((dist > 1e-6)[:, None], d / np.maximum(dist, 1e-9)[:, None], fwd)
    out = np.array(ball)
    out[inside] = closest[inside] + direction[inside] * need
    return out
