"""Decode stage: one frame of network outputs advances the state.

Root: the frame's step (dx, dy, dyaw), faded to 0 with the predicted Stand value, its travel
moved `root_follow` of the way to the commanded velocity and, in a spin, blended towards the
spin's held travel and turn, integrated. The trajectory moves on one sample:
its current key from the root output, its future the predicted keys (interpolated). Posture: the
blend of the prediction and previous + velocity / 30. Contacts; phases by `advance_phases` on the
7 keys now .. +1 s with the predicted update / state vectors.
"""
from __future__ import annotations

import numpy as np

from ..features import FPS, FRAME_S, advance_phases
from .encode import CONTROL, NOW, PAST, POSTURE, ROOT, Encoder, Outputs, from_root, interpolate_keys, pack
from .trajectory import STAND
from .vectors import clip, length, to_world, unit, wrap, yaw_vec


def advance(st, encoder: Encoder, s, out: Outputs) -> np.ndarray:
    """Move the root, the trajectory, the posture, contacts and phases on by one frame; returns the
    new facings (N, 2)."""
    n = len(st.root_pos)
    root = out.root
    stand = clip(root[:, ROOT.actions][:, STAND], 0.0, 1.0)
    fade = 1.0 - clip((stand - s.stand_fade_from) / max(1.0 - s.stand_fade_from, 1e-6), 0.0, 1.0)
    old_facing = yaw_vec(st.root_yaw)
    delta = np.zeros((n, 3))
    delta[:, :2] = root[:, ROOT.delta] * fade[:, None]
    delta = to_world(old_facing, delta)
    # The root follows the command (`root_follow`), as the network moves it (faded with its Stand).
    follow = (st.target_velocity - delta[:, :2] / FRAME_S) * (s.root_follow * fade)[:, None]
    st.follow_step = follow * FRAME_S
    delta[:, :2] += st.follow_step
    dyaw = root[:, ROOT.turn][:, 0] * fade
    ws = st.spin_weight
    spin = ws.any()
    if spin:  # a spin turns the root itself (`spin.turn_root`) and keeps the travel velocity in the world
        delta[:, :2] += (st.spin_velocity * FRAME_S - delta[:, :2]) * ws[:, None]
        dyaw = dyaw + (st.heading_step - dyaw) * ws
    st.root_pos = st.root_pos + delta
    st.root_yaw = wrap(st.root_yaw + dyaw)
    facing = yaw_vec(st.root_yaw)
    # Trajectory: one sample on; the current one from the root output; the future predicted.
    now = from_root(root, ROOT, facing, None)  # the current key's values, turned into the world
    now[:, ROOT.velocity] += follow  # (the trajectory's velocity is the root's)
    if spin:
        now[:, ROOT.velocity] += (st.spin_velocity - now[:, ROOT.velocity]) * ws[:, None]
    current = pack(CONTROL, position=st.root_pos[:, :2], direction=facing, velocity=now[:, ROOT.velocity],
                   pivot=now[:, ROOT.pivot], momentum=now[:, ROOT.momentum], actions=now[:, ROOT.actions])
    st.actions = root[:, ROOT.actions].copy()
    keys = np.concatenate([current[:, None], from_root(out.future, CONTROL, facing, st.root_pos)], axis=1)
    st.traj[:, :PAST] = st.traj[:, 1:PAST + 1]
    st.traj[:, NOW:] = interpolate_keys(keys)
    st.traj[:, NOW:, CONTROL.direction] = unit(st.traj[:, NOW:, CONTROL.direction])
    # Posture: blend of the prediction and previous + velocity / fps; the step towards the
    # extrapolation is limited, so a wild velocity cannot pull a bone away.
    posture = encoder.posture_to_world(out.posture, facing, st.root_pos)
    position = posture[..., POSTURE.position]
    extrapolated = st.posture[..., POSTURE.position] + posture[..., POSTURE.velocity] / FPS
    pull = extrapolated - position
    size = length(pull, True)
    pull *= np.minimum(1.0, s.posture_blend_limit / np.maximum(size, 1e-12))
    posture[..., POSTURE.position] += (1.0 - s.posture_blend) * pull
    st.posture = posture
    # Contacts and phases.
    contacts = clip(out.contacts, 0.0, 1.0)
    st.contacts = contacts
    st.contact_hist[:, :PAST] = st.contact_hist[:, 1:]
    st.contact_hist[:, PAST] = contacts
    st.phase_future = advance_phases(st.phase_future, out.phase_update, out.phase_state)
    st.phase_hist[:, :PAST] = st.phase_hist[:, 1:]
    st.phase_hist[:, PAST] = st.phase_future[:, 0]
    return facing
