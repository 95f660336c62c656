"""Resampling to the network's rate (30 Hz) with the paper's frame-shift variants.

The paper downsamples 60 Hz capture to 30 Hz and exports it twice, shifted by one source frame,
to double the data without inventing poses. For integer ratios (120 -> 30, 60 -> 30) frames are
picked exactly; other ratios interpolate (slerp for rotations, linear for translations).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from . import quat
from .clip import Clip


def resample(clip: Clip, fps: float = 30.0, shift: int = 0) -> Clip:
    """The clip at `fps`, starting `shift` source frames in."""
    ratio = clip.fps / fps
    if ratio < 1 - 1e-9:
        raise ValueError(f"cannot upsample {clip.name} from {clip.fps} Hz to {fps} Hz")
    name = f"{clip.name}@{fps:g}hz" + (f"+{shift}" if shift else "")
    if abs(ratio - round(ratio)) < 1e-6:
        return clip.with_frames(np.arange(shift, clip.frames, int(round(ratio))), fps=fps, name=name)
    times = np.arange(shift, clip.frames - 1 + 1e-9, ratio)
    lo = np.floor(times).astype(int)
    hi = np.minimum(lo + 1, clip.frames - 1)
    t = times - lo
    rot = quat.slerp(clip.rotations[lo], clip.rotations[hi], t[:, None])
    trans = clip.translations[lo] * (1 - t)[:, None, None] + clip.translations[hi] * t[:, None, None]
    ball = None if clip.ball is None else clip.ball[lo] * (1 - t)[:, None] + clip.ball[hi] * t[:, None]
    return replace(clip, rotations=quat.make_continuous(rot), translations=trans, ball=ball, fps=fps, name=name)


def frame_shift_variants(clip: Clip, fps: float = 30.0, shifts: int | None = 2) -> list[Clip]:
    """Resampled copies shifted by 0, 1, ... source frames (`None`: every distinct shift)."""
    ratio = max(int(round(clip.fps / fps)), 1)
    count = ratio if shifts is None else min(shifts, ratio)
    return [resample(clip, fps, shift) for shift in range(count)]
