"""Feature extraction from clips: root frames, control trajectories, posture, ball, contacts, phases.

Everything is expressed in the current root frame: the hips projected to the floor, facing from the
hip and shoulder lines (lmp.md section 4). Functions take whole clips (F frames) and return (F, ...)
arrays, so the dataset builder fills every frame at once; the runtime uses the same functions on
its own history buffers.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quat
from .features import (BALL_CONTROL_RADIUS, BALL_KEYS, CONTROL_PER_KEY, FUTURE_KEYS, KEY_STEP, KEYS,
                       OPPONENT_RADIUS, PAST_KEYS, PHASE_KEYS, FeatureLayout)

# Bone axes used for the posture features (in the joint's frame): Courtside's forward (-Y, the way a
# Y-up BVH character faces after the axis change) and up (+Z).
FORWARD_AXIS = np.array([0.0, -1.0, 0.0])
UP_AXIS = np.array([0.0, 0.0, 1.0])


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
        return rotate_into(f, d)

    def dirs_to_local(self, frame: np.ndarray, vectors: np.ndarray) -> np.ndarray:
        return rotate_into(self.facing[frame], vectors)


def rotate_into(facing: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Express vectors (F, ..., 2 or 3) in the frame whose x axis is `facing` (F, 2), z up."""
    c = facing[:, 0].reshape((-1,) + (1,) * (vectors.ndim - 2))
    s = facing[:, 1].reshape((-1,) + (1,) * (vectors.ndim - 2))
    out = np.array(vectors, dtype=float)
    out[..., 0] = c * vectors[..., 0] + s * vectors[..., 1]
    out[..., 1] = -s * vectors[..., 0] + c * vectors[..., 1]
    return out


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
    """Control values (F, K, 17) at key frames `keys` (F, K), in the root frame of `reference` (F,)."""
    pos = root.to_local(reference, root.position[keys])[..., :2]
    direction = rotate_into(root.facing[reference], root.facing[keys])
    vel = rotate_into(root.facing[reference], velocity[keys])
    piv = pivot[keys].copy()
    piv[..., :2] = rotate_into(root.facing[reference], piv[..., :2])
    mom = momentum[keys].copy()
    mom[..., :2] = rotate_into(root.facing[reference], mom[..., :2])
    out = np.concatenate([pos, direction, vel, piv, mom, actions[keys]], axis=-1)
    assert out.shape[-1] == CONTROL_PER_KEY
    return out


def dribble_pivot(root: RootFrames, ball: np.ndarray, floor_at, fps: float, smooth_s: float = 0.25):
    """Pivot (F, 3): smoothed horizontal unit direction root -> ball and smoothed ball height;
    momentum (F, 3): rate of change of the pivot direction and smoothed |ball vertical speed|.
    Unknown ball frames give zeros."""
    frames = len(ball)
    known = ~np.isnan(ball).any(axis=-1)
    safe = np.where(known[:, None], ball, root.position)
    d = safe[:, :2] - root.position[:, :2]
    d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
    height = np.where(known, safe[:, 2] - floor_at(safe), 0.0)
    vz = np.abs(np.gradient(height)) * fps
    width = max(int(round(smooth_s * fps)), 1)
    pivot = _box(np.column_stack([d * known[:, None], height]), width)
    turn = np.gradient(pivot[:, :2], axis=0) * fps
    momentum = np.column_stack([turn, _box(vz * known, width)])
    return pivot, momentum.reshape(frames, 3)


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
    fwd = quat.rotate(g_rot[:, bones], FORWARD_AXIS)
    up = quat.rotate(g_rot[:, bones], UP_AXIS)
    return np.concatenate([root.to_local(reference, pos[reference]), root.dirs_to_local(reference, fwd[reference]),
                           root.dirs_to_local(reference, up[reference]), root.dirs_to_local(reference, vel[reference])],
                          axis=-1)


def ball_features(root: RootFrames, ball: np.ndarray, fps: float, keys: np.ndarray, reference: np.ndarray):
    """(F, K, 7): control weight w = clamp(1 - horizontal distance / 1.25 m), w * position, w * velocity."""
    known = ~np.isnan(ball).any(axis=-1)
    safe = np.where(known[:, None], ball, 0.0)
    vel = np.where(known[:, None], np.gradient(safe, axis=0) * fps, 0.0)
    dist = np.linalg.norm(safe[keys, :2] - root.position[keys, :2], axis=-1)
    w = np.clip(1.0 - dist / BALL_CONTROL_RADIUS, 0.0, 1.0) * known[keys]
    pos = root.to_local(reference, safe[keys])
    v = root.dirs_to_local(reference, vel[keys])
    return np.concatenate([w[..., None], w[..., None] * pos, w[..., None] * v], axis=-1)


def phase_updates(vectors: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """(F, K, B, 4): update vector (amplitude at t+1 times the phase step) and state vector (t+1)."""
    nxt = np.minimum(keys + 1, len(vectors) - 1)
    a, b = vectors[keys], vectors[nxt]
    step = (np.arctan2(b[..., 0], b[..., 1]) - np.arctan2(a[..., 0], a[..., 1])) / (2 * np.pi)
    step = (step + 0.5) % 1.0 - 0.5
    amp = np.linalg.norm(b, axis=-1, keepdims=True)
    update = amp * np.stack([np.sin(2 * np.pi * step), np.cos(2 * np.pi * step)], axis=-1)
    return np.concatenate([update, b], axis=-1)


def opponent_free(frames: int, bones: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """No opponent: weights 0, vectors 0, per-bone distances at the 5 m clamp."""
    return (np.zeros((frames, KEYS)), np.zeros((frames, KEYS * 6)), np.full((frames, bones), OPPONENT_RADIUS))


KEY_OFFSETS = np.arange(-PAST_KEYS, FUTURE_KEYS + 1) * KEY_STEP  # 13 keys
BALL_KEY_OFFSETS = KEY_OFFSETS[:BALL_KEYS]  # past to now
PHASE_KEY_OFFSETS = KEY_OFFSETS[PAST_KEYS:PAST_KEYS + PHASE_KEYS]  # now to +1 s

__all__ = ["FeatureLayout", "RootFrames", "root_frames", "key_frames", "control_rows", "dribble_pivot", "posture",
           "ball_features", "phase_updates", "opponent_free", "KEY_OFFSETS", "BALL_KEY_OFFSETS",
           "PHASE_KEY_OFFSETS"]
