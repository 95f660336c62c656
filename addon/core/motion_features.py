"""Feature extraction from clips: root frames, control trajectories, posture, ball, contacts, phases.

Everything is expressed in the current root frame: the hips projected to the floor, facing from the
hip and shoulder lines (lmp.md section 4). Functions take whole clips (F frames) and return (F, ...)
arrays, so the dataset builder fills every frame at once. The rows themselves are made by the
encoder the runtime uses too (`core.runtime.encode`): this module only gathers a clip's world
values at the key frames.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quat
from .features import BALL_KEYS, FUTURE_KEYS, KEY_STEP, PAST_KEYS, PHASE_KEYS, FeatureLayout
from .runtime.encode import BALL, BALL_OUTPUT, CONTROL, POSTURE, ROOT, ball_keys, pack, to_root
from .runtime.vectors import to_local

# Bone axes used for the posture features (in the joint's frame): Courtside's forward (-Y, the way a
# Y-up BVH character faces after the axis change) and up (+Z).
FORWARD_AXIS = np.array([0.0, -1.0, 0.0])
UP_AXIS = np.array([0.0, 0.0, 1.0])
PIVOT_SMOOTH_S = 0.25  # the dribble pivot's box smoothing


@dataclass
class RootFrames:
    """Per-frame root: position on the floor (F, 3), facing unit vector (F, 2) and yaw (F,)."""

    position: np.ndarray
    facing: np.ndarray

    @property
    def yaw(self) -> np.ndarray:
        return np.arctan2(self.facing[:, 1], self.facing[:, 0])

    def to_local(self, frame: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Points (F, ..., 3) into the root frame of `frame` (F,): x forward, y left, z up."""
        f = self.facing[frame]
        d = points - self.position[frame].reshape(f.shape[:1] + (1,) * (points.ndim - 2) + (3,))
        return to_local(f, d)

    def dirs_to_local(self, frame: np.ndarray, vectors: np.ndarray) -> np.ndarray:
        return to_local(self.facing[frame], vectors)


def root_frames(world_pos: np.ndarray, names, roles: dict, floor_at, smooth_frames: int = 0) -> RootFrames:
    """Root on the floor under the hips, facing perpendicular to the hip + shoulder lines."""
    idx = {n: i for i, n in enumerate(names)}
    hips = world_pos[:, idx[roles["hips"]]]
    lateral = np.zeros((len(world_pos), 3))
    for left, right in (("left_upper_leg", "right_upper_leg"), ("left_upper_arm", "right_upper_arm")):
        if roles.get(left) in idx and roles.get(right) in idx:
            lateral += world_pos[:, idx[roles[left]]] - world_pos[:, idx[roles[right]]]
    facing = np.stack([lateral[:, 1], -lateral[:, 0]], axis=-1)  # lateral x up: left-pointing -> forward
    if smooth_frames > 1:
        kernel = np.ones(smooth_frames) / smooth_frames
        pad = np.pad(facing, ((smooth_frames // 2, smooth_frames - 1 - smooth_frames // 2), (0, 0)), mode="edge")
        facing = np.stack([np.convolve(pad[:, k], kernel, mode="valid") for k in range(2)], axis=-1)
    facing /= np.maximum(np.linalg.norm(facing, axis=-1, keepdims=True), 1e-9)
    position = hips.copy()
    position[:, 2] = floor_at(hips)
    return RootFrames(position, facing)


def key_frames(frames: int, offsets) -> np.ndarray:
    """(F, K) frame index of each key offset (in frames) from every frame, clamped to the clip."""
    return np.clip(np.arange(frames)[:, None] + np.asarray(offsets)[None], 0, frames - 1)


def control_rows(root: RootFrames, velocity: np.ndarray, pivot: np.ndarray, momentum: np.ndarray,
                 actions: np.ndarray, keys: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Control rows (F, K, 17) at key frames `keys` (F, K), in the root frame of `reference` (F,)."""
    rows = pack(CONTROL, position=root.position[keys][..., :2], direction=root.facing[keys], velocity=velocity[keys],
                pivot=pivot[keys], momentum=momentum[keys], actions=actions[keys])
    return to_root(rows, CONTROL, root.facing[reference], root.position[reference])


def root_outputs(root: RootFrames, velocity: np.ndarray, pivot: np.ndarray, momentum: np.ndarray,
                 actions: np.ndarray, now: np.ndarray, nxt: np.ndarray) -> np.ndarray:
    """Root rows (F, 16) of the step from frame `now` to `nxt`: the step in now's root frame, the
    current values in nxt's."""
    delta = root.to_local(now, root.position[nxt])[:, :2]
    turn = np.arctan2(np.sin(root.yaw[nxt] - root.yaw), np.cos(root.yaw[nxt] - root.yaw))
    rows = pack(ROOT, delta=delta, turn=turn[:, None], velocity=velocity[nxt], pivot=pivot[nxt],
                momentum=momentum[nxt], actions=actions[nxt])
    return to_root(rows, ROOT, root.facing[nxt], None)


def dribble_pivot(root: RootFrames, ball: np.ndarray, floor_at, fps: float, smooth_s: float = PIVOT_SMOOTH_S):
    """Pivot (F, 3): smoothed horizontal unit direction root -> ball and smoothed ball height;
    momentum (F, 3): rate of change of the pivot direction and smoothed |ball vertical speed|.
    Unknown ball frames give zeros."""
    frames = len(ball)
    known = ~np.isnan(ball).any(axis=-1)
    safe = np.where(known[:, None], ball, root.position)
    d = safe[:, :2] - root.position[:, :2]
    d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
    height = np.where(known, safe[:, 2] - floor_at(safe), 0.0)
    vz = np.abs(known_gradient(height, known)) * fps
    width = max(int(round(smooth_s * fps)), 1)
    pivot = _box(np.column_stack([d * known[:, None], height]), width)
    turn = np.gradient(pivot[:, :2], axis=0) * fps
    momentum = np.column_stack([turn, _box(vz * known, width)])
    return pivot, momentum.reshape(frames, 3)


def known_gradient(values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """np.gradient along axis 0 (per frame) within each run of `known` frames: one-sided at a run's
    ends, 0 for a frame known alone and for unknown frames. (Over the whole track, a known frame
    next to an unknown one would difference against the unknown's placeholder: a ball 1 m up
    beside a gap moving at 15 m/s.)"""
    out = np.zeros(np.shape(values), dtype=float)
    edges = np.flatnonzero(np.diff(np.r_[0, np.asarray(known, dtype=np.int8), 0]))
    for start, end in zip(edges[::2], edges[1::2]):
        if end - start > 1:
            out[start:end] = np.gradient(values[start:end], axis=0)
    return out


def _box(x: np.ndarray, width: int) -> np.ndarray:
    if width <= 1:
        return x
    kernel = np.ones(width) / width
    pad_spec = [(width // 2, width - 1 - width // 2)] + [(0, 0)] * (x.ndim - 1)
    pad = np.pad(x, pad_spec, mode="edge")
    if x.ndim == 1:
        return np.convolve(pad, kernel, mode="valid")
    return np.stack([np.convolve(pad[:, k], kernel, mode="valid") for k in range(x.shape[1])], axis=-1)


def posture(g_rot: np.ndarray, g_pos: np.ndarray, bones: list[int], root: RootFrames, fps: float,
            reference: np.ndarray | None = None) -> np.ndarray:
    """(F, B, 12): position, forward axis, up axis, velocity of each posture bone in the root frame."""
    frames = len(g_pos)
    reference = np.arange(frames) if reference is None else reference
    pos = g_pos[:, bones]
    vel = np.gradient(pos, axis=0) * fps
    rot = g_rot[reference][:, bones]
    rows = pack(POSTURE, position=pos[reference], forward=quat.rotate(rot, FORWARD_AXIS),
                up=quat.rotate(rot, UP_AXIS), velocity=vel[reference])
    return to_root(rows, POSTURE, root.facing[reference], root.position[reference])


def ball_features(root: RootFrames, ball: np.ndarray, fps: float, keys: np.ndarray, reference: np.ndarray):
    """(F, K, 7): control weight w = clamp(1 - horizontal distance / 1.25 m), w * position, w * velocity."""
    known = ~np.isnan(ball).any(axis=-1)
    safe = np.where(known[:, None], ball, 0.0)
    vel = known_gradient(safe, known) * fps
    return ball_keys(safe[keys], vel[keys], root.position[keys, :2], root.facing[reference],
                     root.position[reference], known[keys])


def ball_outputs(root: RootFrames, ball: np.ndarray, fps: float, nxt: np.ndarray) -> np.ndarray:
    """(F, 13) ball output rows for frame `nxt`: the ball keys' fields; the ball's own rotation is
    not captured (zeros)."""
    rows = ball_features(root, ball, fps, nxt[:, None], nxt)[:, 0]
    return pack(BALL_OUTPUT, weight=rows[:, BALL.weight], position=rows[:, BALL.position],
                velocity=rows[:, BALL.velocity], forward_change=np.zeros((len(rows), 3)),
                up_change=np.zeros((len(rows), 3)))


def phase_updates(vectors: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """(F, K, B, 4): update vector (amplitude at t+1 times the phase step) and state vector (t+1)."""
    nxt = np.minimum(keys + 1, len(vectors) - 1)
    a, b = vectors[keys], vectors[nxt]
    step = (np.arctan2(b[..., 0], b[..., 1]) - np.arctan2(a[..., 0], a[..., 1])) / (2 * np.pi)
    step = (step + 0.5) % 1.0 - 0.5
    amp = np.linalg.norm(b, axis=-1, keepdims=True)
    update = amp * np.stack([np.sin(2 * np.pi * step), np.cos(2 * np.pi * step)], axis=-1)
    return np.concatenate([update, b], axis=-1)


KEY_OFFSETS = np.arange(-PAST_KEYS, FUTURE_KEYS + 1) * KEY_STEP  # 13 keys
BALL_KEY_OFFSETS = KEY_OFFSETS[:BALL_KEYS]  # past to now
PHASE_KEY_OFFSETS = KEY_OFFSETS[PAST_KEYS:PAST_KEYS + PHASE_KEYS]  # now to +1 s

__all__ = ["FeatureLayout", "RootFrames", "root_frames", "key_frames", "control_rows", "root_outputs",
           "dribble_pivot", "known_gradient", "posture", "ball_features", "ball_outputs", "phase_updates", "KEY_OFFSETS", "BALL_KEY_OFFSETS",
           "PHASE_KEY_OFFSETS", "PIVOT_SMOOTH_S"]
