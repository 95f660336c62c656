"""Resampling: clips to the network's rate (30 Hz) with the paper's frame-shift variants (the
dataset builder), and takes to one common rate for export (`resample_take`, `common_rate`).

The paper downsamples 60 Hz capture to 30 Hz and exports it twice, shifted by one source frame,
to double the data without inventing poses. For whole-number ratios (120 -> 30, 60 -> 30) frames
are picked exactly (`picked_frames`, which also picks a clip's analysis: contacts, labels, phases);
other ratios interpolate (slerp for rotations, linear for translations).

Quick starts (`quick_start_times`, a training option): the CMU clips start from standing slowly
(10 % to 90 % of the speed in 0.6-1.9 s, median 1.1), slower than a game's controls ask for. A game
animator speeds up start animations for responsiveness; this does the same to a clip's starts by
playing them faster, most where the character is slowest (the lean before the first step) and not
at all once it reaches its speed, so the speed rises faster and never overshoots (module notes at
`quick_start_rate`).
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
    return resample_at(clip, np.arange(shift, clip.frames - 1 + 1e-9, ratio), fps, name)


def resample_at(clip: Clip, times: np.ndarray, fps: float, name: str) -> Clip:
    """The clip sampled at source-frame `times` (fractional, increasing), played back at `fps`:
    rotations slerp, translations and the ball lerp between the two source frames around each."""
    times = np.clip(np.asarray(times, dtype=float), 0, clip.frames - 1)
    lo = np.floor(times).astype(int)
    hi = np.minimum(lo + 1, clip.frames - 1)
    t = times - lo
    rot = quat.slerp(clip.rotations[lo], clip.rotations[hi], t[:, None])
    trans = clip.translations[lo] * (1 - t)[:, None, None] + clip.translations[hi] * t[:, None, None]
    ball = None if clip.ball is None else clip.ball[lo] * (1 - t)[:, None] + clip.ball[hi] * t[:, None]
    return replace(clip, rotations=quat.make_continuous(rot), translations=trans, ball=ball, fps=fps, name=name)


# -- quick starts (training) -------------------------------------------------------------------------

# A start from standing: the speed leaves START_STILL_M_S and gets to at least START_MOVING_M_S
# within START_WINDOW_S (the evaluation's `start_rise_s` row measures the same starts).
START_STILL_M_S, START_MOVING_M_S, START_WINDOW_S = 0.15, 0.8, 2.0
QUICK_START_LEAD_S = 0.3  # the speed-up fades in over this before the speed leaves standing


def start_spans(speed: np.ndarray, fps: float, still: float = START_STILL_M_S, moving: float = START_MOVING_M_S,
                window_s: float = START_WINDOW_S) -> list[tuple[int, int, float]]:
    """The starts from standing of a speed track (F,): (frame the speed leaves `still`, frame of the
    highest speed within `window_s` after, that speed), for each whose highest is at least `moving`."""
    speed = np.asarray(speed, dtype=float)
    window = max(int(round(window_s * fps)), 1)
    out = []
    for i in np.flatnonzero((speed[:-1] < still) & (speed[1:] >= still)):
        ahead = speed[i:i + window + 1]
        top = int(np.argmax(ahead))
        if ahead[top] >= moving:
            out.append((int(i), int(i + top), float(ahead[top])))
    return out


def quick_start_rate(speed: np.ndarray, fps: float, speedup: float, lead_s: float = QUICK_START_LEAD_S) -> np.ndarray:
    """(F,) playback rate (1 = as captured) that plays a track's starts up to `speedup` times faster.

    Through a start the rate is 1 + (speedup - 1) (1 - v / v_top) for the speed v and the start's
    top speed v_top: fastest at standing, 1 at the top. Played this way the speed becomes r v, which
    rises with v for speedup <= 2 (d(r v)/dv = 1 + (speedup - 1)(1 - 2 v / v_top) >= 2 - speedup), so
    a start speeds up without overshooting its top; before the speed leaves standing the rate fades
    in over `lead_s` (the weight shift before the first step is where the captures are slowest).
    Overlapping starts take the larger rate."""
    if not 1.0 <= speedup <= 2.0:
        raise ValueError(f"quick-start speed-up {speedup} is outside 1-2")
    speed = np.asarray(speed, dtype=float)
    rate = np.ones(len(speed))
    lead = max(int(round(lead_s * fps)), 1)
    for begin, top, top_speed in start_spans(speed, fps):
        fade = np.arange(max(begin - lead, 0), begin)
        rate[fade] = np.maximum(rate[fade], 1 + (speedup - 1) * (fade - (begin - lead) + 1) / (lead + 1))
        span = np.arange(begin, top + 1)
        share = 1 - np.clip(speed[span] / top_speed, 0.0, 1.0)
        rate[span] = np.maximum(rate[span], 1 + (speedup - 1) * share)
    return rate


def quick_start_times(rate: np.ndarray, source_fps: float, fps: float = FPS, shift: float = 0.0) -> np.ndarray:
    """Source-frame times of the output frames at `fps` when the source plays at `rate` (F,) times
    its speed: each output frame advances rate x (source frames per output frame), the rate read at
    the frame it leaves (a first-order step: at most 2 % faster than the top at a 2x start's end).
    All ones is the plain resampling from `shift`."""
    step, frames = source_fps / fps, np.arange(len(rate))
    times, t, last = [], float(shift), len(rate) - 1
    while t <= last + 1e-9:
        times.append(t)
        t += step * float(np.interp(t, frames, rate))
    return np.array(times)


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
