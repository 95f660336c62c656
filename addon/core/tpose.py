"""T-pose (calibration pose) detection: arms out sideways, level, and a jump to the next frame.

Capture sessions usually start (sometimes end) with a calibration pose that is not part of the
motion; every CMU file has one at frame 0. Only the first and last frames are candidates.
"""
from __future__ import annotations

import numpy as np

from .clip import Clip

ARM_LEVEL_MIN = 0.85  # horizontal share of the shoulder->hand vector (about 30 degrees)
ARMS_OPPOSED_MAX = -0.8  # cosine between the two arms (pointing apart)
JUMP_RATIO_MIN = 4.0  # pose change to the neighbour frame against the clip's median change


def _arm_vectors(clip: Clip, positions: np.ndarray):
    roles = clip.roles
    names = clip.skeleton.names
    vectors = []
    for side in ("left", "right"):
        root = roles.get(f"{side}_upper_arm") or roles.get(f"{side}_shoulder")
        hand = roles.get(f"{side}_hand")
        if not root or not hand:
            return None
        vectors.append(positions[:, names.index(hand)] - positions[:, names.index(root)])
    return vectors


def tpose_score(clip: Clip, positions: np.ndarray) -> np.ndarray:
    """Per frame True where both arms are level and point away from each other."""
    arms = _arm_vectors(clip, positions)
    if arms is None:
        return np.zeros(len(positions), dtype=bool)
    level = []
    for v in arms:
        length = np.maximum(np.linalg.norm(v, axis=-1), 1e-9)
        level.append(np.linalg.norm(v[:, :2], axis=-1) / length >= ARM_LEVEL_MIN)
    a, b = (v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9) for v in arms)
    opposed = np.sum(a * b, axis=-1) <= ARMS_OPPOSED_MAX
    return level[0] & level[1] & opposed


def _pose_change(positions: np.ndarray) -> np.ndarray:
    """Mean joint displacement between consecutive frames, root motion removed."""
    local = positions - positions[:, :1]
    return np.linalg.norm(np.diff(local, axis=0), axis=-1).mean(axis=-1)


def detect_tpose(clip: Clip) -> int | None:
    """Index of the calibration frame (first or last), or None.

    Forward kinematics runs only on the candidates, their neighbours and a sample of frame pairs
    for the typical pose change, not on the whole clip.
    """
    n = clip.frames
    if n < 3:
        return None
    sample = np.linspace(1, n - 3, num=min(n - 3, 200)).astype(int) if n > 3 else np.array([1])
    frames = np.concatenate([[0, 1, n - 2, n - 1], sample, sample + 1])
    positions = clip.with_frames(frames).world_positions()
    tpose = tpose_score(clip, positions[:4])
    ends = _pose_change(positions[:4])  # 0->1, 1->n-2 (ignored), n-2->n-1
    pairs = _pose_change(np.stack([positions[4:4 + len(sample)], positions[4 + len(sample):]], axis=1)
                         .reshape(-1, *positions.shape[1:]))[::2]
    typical = max(float(np.median(pairs)), 1e-6)
    for frame, index, step in ((0, 0, ends[0]), (n - 1, 3, ends[2])):
        if tpose[index] and step >= JUMP_RATIO_MIN * typical:
            return frame
    return None


def remove_frame(clip: Clip, frame: int) -> Clip:
    """Drop the calibration frame (the standing height comes from the rest offsets, `Clip.height`)."""
    # The first or last frame (the only candidates): a slice, so a long clip is not copied.
    keep = (slice(1, None) if frame == 0 else slice(0, -1) if frame == clip.frames - 1
            else np.delete(np.arange(clip.frames), frame))
    return clip.with_frames(keep, tpose_frame=frame)


HELD_POSE_MIN_S = 0.1  # a pose repeated exactly for this long at an end is no motion


def held_pose_ends(clip: Clip) -> tuple[int, int]:
    """(leading, trailing) frames that repeat their neighbour's pose exactly (every rotation and
    translation equal): a capture exported past the take holds the last pose (CMU 06_02 ends with
    0.67 s of one frame). Real motion never repeats bit for bit, so a run of HELD_POSE_MIN_S or more
    at an end is no motion; shorter runs count as 0, and so does a clip of one pose throughout."""
    if clip.frames < 2:
        return 0, 0
    same = ((np.diff(clip.rotations, axis=0) == 0).all(axis=(1, 2))
            & (np.diff(clip.translations, axis=0) == 0).all(axis=(1, 2)))  # frame i + 1 repeats frame i
    if same.all():
        return 0, 0  # one pose throughout (a rest or reference pose): nothing to trim it to
    lead, trail = int(np.argmin(same)), int(np.argmin(same[::-1]))
    minimum = max(int(round(HELD_POSE_MIN_S * clip.fps)), 1)
    return (lead if lead >= minimum else 0), (trail if trail >= minimum else 0)


def trim_held_pose(clip: Clip) -> Clip:
    """The clip without its held-pose ends (`held_pose_ends`); the clip itself when it has none."""
    lead, trail = held_pose_ends(clip)
    if not lead and not trail:
        return clip
    # A leading hold keeps its last frame (the motion starts from it); a trailing one its first.
    return clip.with_frames(slice(lead, clip.frames - trail))
