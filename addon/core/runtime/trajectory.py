"""Trajectory stage: the controls become a target trajectory over the next second, blended into
the network's predicted future samples PFNN-style (positions through their per-sample deltas,
weights 1 - (1 - tau)^bias growing from now to +1 s).

The target: travel velocity from the stick in the heading frame (walk to sprint speed), facing
the heading plus the spin so far, actions from the speed and the buttons, and the dribble pivot
(where, how high, how fast) when the character has the ball.
"""
from __future__ import annotations

import functools

import numpy as np

from ..features import FPS, FRAME_S
from ..labels import LABELS
from .channels import COLUMN, INTERACTION, MOVE
from .encode import CONTROL, NOW, PAST
from .vectors import clip, length, smoothstep, unit, wrap, yaw_vec

STAND, MOVE_LABEL, DRIBBLE, HOLD, SHOOT = (LABELS.index(name) for name in ("stand", "move", "dribble", "hold", "shoot"))
STOP_SPEED = 1.0  # m/s: the Stand / Move actions cross over below this travel speed
INTERACTION_DEADZONE = 0.1  # an interaction vector shorter than this leaves the pivot to the network
KNOB_DEADZONE = 0.01  # dribble height / frequency this close to 0.5 leave them to the network
TAU = np.arange(1, PAST + 1) / FPS  # (30,) seconds ahead of each future sample


@functools.lru_cache(maxsize=16)
def blend_weight(strength: float, bias: float) -> np.ndarray:
    """(1, 30, 1) read-only weights strength * (1 - (1 - tau)^bias) of the target in the future."""
    w = (strength * (1.0 - (1.0 - TAU) ** bias))[None, :, None]
    w.flags.writeable = False
    return w


def advance_heading(st, values: np.ndarray, s, heading_step=None) -> np.ndarray:
    """The heading turns by this frame's step (the turn rate, or the per-step turn a pad gave);
    returns the turn rate (N,) rad/s."""
    rate = values[:, COLUMN["turn"]] * s.turn_rate
    step = rate * FRAME_S if heading_step is None else np.where(np.isnan(heading_step), rate * FRAME_S, heading_step)
    st.heading = st.heading + step
    st.heading_step = step
    return rate


def blend_target(st, values: np.ndarray, s, rate: np.ndarray, has_ball: np.ndarray) -> np.ndarray:
    """Blend the controls' target into st.traj's future samples; returns the target travel
    velocity of the next sample (N, 2), world."""
    n = len(values)
    move = values[:, MOVE].copy()
    norm = length(move, True)
    move = np.where(norm > 1.0, move / np.maximum(norm, 1e-9), move)
    magnitude = np.minimum(norm[:, 0], 1.0)
    sprint = clip(values[:, COLUMN["sprint"]], 0, 1)
    interaction = values[:, INTERACTION]
    d_height, d_freq = values[:, COLUMN["dribble_height"]], values[:, COLUMN["dribble_frequency"]]
    hold, shoot = clip(values[:, COLUMN["hold"]], 0, 1), clip(values[:, COLUMN["shoot"]], 0, 1)
    # Target over the 30 future samples. The facing is the heading plus the spin so far: the spin
    # itself turns the root (`spin.turn_root`), so the network is asked to keep the facing it has.
    heading = st.heading[:, None] + rate[:, None] * TAU  # (N, 30)
    facing = yaw_vec(heading + st.spin_offset[:, None])  # (N, 30, 2)
    speed = magnitude * (s.walk_speed + sprint * (s.sprint_speed - s.walk_speed))
    m_dir = unit(move)
    c, si = np.cos(heading), np.sin(heading)
    velocity = np.empty(heading.shape + (2,))
    velocity[..., 0] = c * m_dir[:, None, 0] - si * m_dir[:, None, 1]
    velocity[..., 1] = si * m_dir[:, None, 0] + c * m_dir[:, None, 1]
    velocity *= speed[:, None, None]
    has_ball = has_ball.astype(float)
    moving = smoothstep(np.minimum(speed, STOP_SPEED))
    actions = np.zeros((n, len(LABELS)))
    actions[:, STAND], actions[:, MOVE_LABEL] = 1.0 - moving, moving
    actions[:, HOLD] = has_ball * np.maximum(hold, shoot)
    actions[:, SHOOT] = has_ball * shoot
    actions[:, DRIBBLE] = has_ball * (1.0 - np.maximum(hold, shoot))
    # PFNN-style blend into the predicted future samples.
    future = st.traj[:, NOW + 1:]
    w_pos, w_dir, w_vel, w_act = (blend_weight(s.control_strength, b) for b in
                                  (s.position_bias, s.direction_bias, s.velocity_bias, s.action_bias))
    if st.spin_weight.any():  # spinning: the future is the held travel and facing, not the network's
        ws = st.spin_weight[:, None, None]
        w_pos, w_dir, w_vel = (np.maximum(w, ws) for w in (w_pos, w_dir, w_vel))
    pred = st.traj[:, NOW:, CONTROL.position]
    deltas = pred[:, 1:] - pred[:, :-1]  # (np.diff, without its wrapper)
    blended = deltas + (velocity * FRAME_S - deltas) * w_pos
    future[..., CONTROL.position] = st.traj[:, NOW, None, CONTROL.position] + np.cumsum(blended, axis=1)
    direction = future[..., CONTROL.direction]
    pred_yaw = np.arctan2(direction[..., 1], direction[..., 0])
    # The way round to the commanded facing comes from the command (the unwrapped lag of the root
    # behind it, `state.facing_lag`), not from the shorter way from the network's own prediction:
    # a 190 degree left turn stays a left turn while the character lags more than half a turn behind.
    turn = st.facing_lag[:, None] + rate[:, None] * TAU - wrap(pred_yaw - st.root_yaw[:, None])
    future[..., CONTROL.direction] = yaw_vec(pred_yaw + turn * w_dir[..., 0])
    future[..., CONTROL.velocity] += (velocity - future[..., CONTROL.velocity]) * w_vel
    future[..., CONTROL.actions] += (actions[:, None] - future[..., CONTROL.actions]) * w_act
    # Dribble interaction: where (interaction vector), how high, how fast.
    w_piv = blend_weight(s.control_strength, s.pivot_bias)[..., 0] * has_ball[:, None]
    wants = length(interaction) > INTERACTION_DEADZONE
    if wants.any():
        local = unit(interaction)
        c2, s2 = facing[..., 0], facing[..., 1]
        world = np.stack([c2 * local[:, None, 0] - s2 * local[:, None, 1],
                          s2 * local[:, None, 0] + c2 * local[:, None, 1]], axis=-1)
        wp = (w_piv * wants[:, None])[..., None]
        pivot = CONTROL.xy("pivot")
        future[..., pivot] += (world - future[..., pivot]) * wp
    # The pivot's height and the momentum's vertical ball speed follow the two dribble knobs.
    for column, value, (low, high) in ((CONTROL.z("pivot"), d_height, s.pivot_height),
                                       (CONTROL.z("momentum"), d_freq, s.pivot_momentum)):
        set_ = np.abs(value - 0.5) > KNOB_DEADZONE
        if set_.any():
            goal = low + clip(value, 0, 1) * (high - low)
            wv = w_piv * set_[:, None]
            future[..., column] += (goal[:, None] - future[..., column]) * wv
    return velocity[:, 0]
