"""Resampling: clips to the network's rate (30 Hz) with the paper's frame-shift variants (the
dataset builder), and takes to one common rate for export (`resample_take`, `common_rate`).

The paper downsamples 60 Hz capture to 30 Hz and exports it twice, shifted by one source frame,
to double the data without inventing poses. For whole-number ratios (120 -> 30, 60 -> 30) frames
are picked exactly (`picked_frames`, which also picks a clip's analysis: contacts, labels, phases);
other ratios interpolate (slerp for rotations, linear for translations).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from . import quat
from .clip import Clip
from .errors import CourtsideError
from .features import FPS
from .take import Take


WHOLE_RATIO_TOLERANCE = 1e-6  # source frames per output frame closer than this to a whole number pick


def _whole_ratio(source_fps: float, fps: float) -> int | None:
    ratio = source_fps / fps
    return int(round(ratio)) if abs(ratio - round(ratio)) < WHOLE_RATIO_TOLERANCE else None


def picked_frames(clip: Clip, fps: float = FPS, shift: int = 0) -> np.ndarray:
    """The source frames of the clip at `fps` starting `shift` frames in, for a rate that divides the
    clip's (a CourtsideError naming the clip otherwise): the frames `resample` keeps, for picking
    per-frame data that cannot be blended (contacts, labels) at the same times."""
    step = _whole_ratio(clip.fps, fps)
    if step is None:
        raise CourtsideError(f"clip rate {clip.fps} Hz is not a whole multiple of {fps} Hz", clip.source)
    return np.arange(shift, clip.frames, step)


def resample(clip: Clip, fps: float = FPS, shift: int = 0) -> Clip:
    """The clip at `fps`, starting `shift` source frames in."""
    ratio = clip.fps / fps
    if ratio < 1 - 1e-9:
        raise ValueError(f"cannot upsample {clip.name} from {clip.fps} Hz to {fps} Hz")
    name = f"{clip.name}@{fps:g}hz" + (f"+{shift}" if shift else "")
    if _whole_ratio(clip.fps, fps) is not None:
        return clip.with_frames(picked_frames(clip, fps, shift), fps=fps, name=name)
    times = np.arange(shift, clip.frames - 1 + 1e-9, ratio)
    lo = np.floor(times).astype(int)
    hi = np.minimum(lo + 1, clip.frames - 1)
    t = times - lo
    rot = quat.slerp(clip.rotations[lo], clip.rotations[hi], t[:, None])
    trans = clip.translations[lo] * (1 - t)[:, None, None] + clip.translations[hi] * t[:, None, None]
    ball = None if clip.ball is None else clip.ball[lo] * (1 - t)[:, None] + clip.ball[hi] * t[:, None]
    return replace(clip, rotations=quat.make_continuous(rot), translations=trans, ball=ball, fps=fps, name=name)


# -- takes at one rate (export) ----------------------------------------------------------------------

def resample_take(take: Take, fps: float) -> Take:
    """The take at `fps` (up or down), covering the same time from its first frame to its last.

    Rotations slerp, translations and the ball lerp (NaN where either neighbour is unknown), phase
    vectors turn along the shorter arc with a linear amplitude, contacts and labels take the nearest
    frame (they are decisions, not quantities to blend). Frames that land on a source frame are that
    frame exactly (120 -> 30 picks every fourth).
    """
    fps = float(fps)
    if not (np.isfinite(fps) and fps > 0):
        raise CourtsideError(f"cannot resample take '{take.name}' to {fps} fps")
    if abs(fps - take.fps) <= 1e-9 * fps:
        return take
    ratio = take.fps / fps  # source frames per output frame
    count = int(np.floor((take.frames - 1) / ratio + 1e-6)) + 1
    times = np.minimum(np.arange(count) * ratio, take.frames - 1)
    lo = np.floor(times + 1e-9).astype(int)
    hi = np.minimum(lo + 1, take.frames - 1)
    t = np.where(times - lo < 1e-9, 0.0, times - lo)
    exact = t == 0.0
    nearest = np.rint(times).astype(int)

    def lerp(a):
        w = t.reshape((-1,) + (1,) * (a.ndim - 1))
        out = a[lo] * (1.0 - w) + a[hi] * w
        out[exact] = a[lo[exact]]  # exact frames stay bit-identical (and NaN-free beside a gap)
        return out

    rotations = quat.slerp(take.rotations[lo], take.rotations[hi], t[:, None])
    rotations[exact] = take.rotations[lo[exact]]
    phases = None
    if take.phases is not None:
        a, b = take.phases[lo].astype(np.float64), take.phases[hi].astype(np.float64)
        angle_a, angle_b = np.arctan2(a[..., 0], a[..., 1]), np.arctan2(b[..., 0], b[..., 1])
        turn = (angle_b - angle_a + np.pi) % (2 * np.pi) - np.pi
        w = t[:, None]
        angle = angle_a + w * turn
        amplitude = np.hypot(a[..., 0], a[..., 1]) * (1 - w) + np.hypot(b[..., 0], b[..., 1]) * w
        phases = np.stack([amplitude * np.sin(angle), amplitude * np.cos(angle)], axis=-1)
        phases[exact] = take.phases[lo[exact]]
        phases = phases.astype(take.phases.dtype)
    pick = (lambda a: None if a is None else a[nearest])
    return Take(name=take.name, skeleton=take.skeleton, rotations=quat.make_continuous(rotations),
                translations=lerp(take.translations), fps=fps,
                ball=None if take.ball is None else lerp(take.ball), contacts=pick(take.contacts),
                phases=phases, labels=pick(take.labels)).validate()


def common_rate(takes, fps: float | None = None, mode: str = "scene") -> tuple[list, list[str]]:
    """Takes at one frame rate for a file that holds them all (USD: one time code rate per stage).

    When the takes already share a rate they are returned as they are. Otherwise they are resampled
    to `fps` (mode "scene": the caller passes the scene's rate), or to the lowest or the highest of
    their rates (mode "lowest" / "highest"). Returns (takes, one note per resampled take).
    """
    if mode not in ("scene", "lowest", "highest"):
        raise ValueError(f"unknown rate mode {mode!r}")
    rates = [float(t.fps) for t in takes]
    if not takes or max(rates) - min(rates) <= 1e-9 * max(rates):
        return list(takes), []
    if mode == "lowest":
        fps = min(rates)
    elif mode == "highest":
        fps = max(rates)
    elif fps is None:
        raise CourtsideError("takes of different frame rates need a rate to resample to")
    out, notes = [], []
    for take in takes:
        resampled = resample_take(take, fps)
        if resampled is not take:
            notes.append(f"resampled {take.name} from {take.fps:g} to {fps:g} fps")
        out.append(resampled)
    return out, notes
