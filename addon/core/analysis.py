"""Clip analysis, in named stages: body points -> ball -> contacts -> labels -> phases.

Everything a clip needs before training, computed from the mocap plus the user's decisions in the
sidecar (contact overrides, label edits, ball source), and written back to the sidecar in one
atomic write at the end, so a failure at any stage leaves the previous sidecar as it was.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .ballsolve import BallSettings, BallSolution, solve_ball
from .clip import Clip
from .contacts import (CONTACT_BONES, BodyPoints, ContactSettings, apply_overrides, ball_contacts, body_points,
                       check_length, foot_contacts, intervals, known_ball_contacts)
from .errors import CourtsideError
from .labels import LABELS, Segment, auto_labels, parse_segments, segments_from_values, values_from_segments
from .phases import PhaseResult, fit_local_phases, min_frames

PHASE_RATE_HZ = 30.0  # the method's rate (lmp.md): phases of faster clips are fitted on every n-th frame


@dataclass
class ClipAnalysis:
    clip: Clip
    points: BodyPoints
    ball: np.ndarray | None  # (F, 3), NaN where unknown; None when the clip has no ball at all
    ball_solution: BallSolution | None
    contacts: np.ndarray  # (F, 5) bool in CONTACT_BONES order, overrides applied
    auto_label_values: np.ndarray  # (F, 5) soft values in LABELS order
    segments: list[Segment]
    labels_edited: bool
    phases: PhaseResult | None  # None: the clip is too short for local phases (phases_missing says why)
    notes: list[str] = field(default_factory=list)
    phases_missing: str | None = None

    @property
    def label_values(self) -> np.ndarray:
        """What training uses: the user's segments when edited, else the soft automatic values."""
        if self.labels_edited:
            return values_from_segments(self.segments, self.clip.frames)
        return self.auto_label_values


def _ball_track(clip: Clip, points: BodyPoints, settings: BallSettings):
    """(track or None, solution or None): the clip's own track, else the solver's."""
    if clip.ball is not None:
        if np.isnan(clip.ball).all():
            raise CourtsideError(f"ball track ({clip.ball_source}) has no position at any frame", clip.source)
        return clip.ball, None
    solution = solve_ball(points, clip.fps, settings)
    if solution.solved_fraction == 0:
        return None, solution
    return solution.positions, solution


def bone_speeds(points: BodyPoints, ball: np.ndarray | None, fps: float) -> np.ndarray:
    """(F, 5) speeds of the contact points (m/s), for the phase amplitudes."""
    def speed(x):
        return np.linalg.norm(np.gradient(x, axis=0), axis=-1) * fps

    ball_speed = np.zeros(len(points.feet)) if ball is None else np.nan_to_num(speed(ball))
    return np.stack([speed(points.feet[:, 0]), speed(points.feet[:, 1]), speed(points.palms[:, 0]),
                     speed(points.palms[:, 1]), ball_speed], axis=1)


def analyze_clip(clip: Clip, sidecar: dict | None = None, contact_settings: ContactSettings | None = None,
                 ball_settings: BallSettings | None = None, progress=None) -> ClipAnalysis:
    """`progress(stage)`, when given, is called as each stage starts (long clips take a while).

    A clip too short for the phase fit (catches, passes, rebounds under ~1 s) still gets its ball,
    contacts and labels; its phases are None and `phases_missing` says why."""
    check_length(clip)
    report = progress or (lambda stage: None)
    sidecar = sidecar or {}
    stored = sidecar.get("contacts") or {}
    contact_settings = contact_settings or ContactSettings.from_json(stored.get("settings"), clip.source)
    ball_settings = ball_settings or BallSettings()
    report("body points")
    points = body_points(clip, contact_settings)
    notes = []
    report("ball")
    ball, solution = _ball_track(clip, points, ball_settings)
    if solution is not None:
        notes += [f"ball not solved over frames {s}-{e}" for s, e in solution.unsolved] + solution.notes
    report("contacts")
    contacts = np.zeros((clip.frames, len(CONTACT_BONES)), dtype=bool)
    contacts[:, :2] = foot_contacts(points, clip.fps, contact_settings)
    if ball is not None:
        if solution is None and np.isnan(ball).any():
            contacts[:, 2:] = ball_contacts(points, ball, contact_settings, clip.source)  # raises, naming frames
        contacts[:, 2:] = known_ball_contacts(points, ball, contact_settings,
                                              None if solution is None else solution.resting, clip.source)
    contacts = apply_overrides(contacts, stored.get("overrides", []), clip.source)
    report("labels")
    under = points.root if ball is None else np.where(np.isnan(ball), points.root, ball)
    values = auto_labels(points.root, ball, contacts[:, 2:4], clip.fps, points.floor_at(under))
    label_data = sidecar.get("labels") or {}
    edited = bool(label_data.get("edited"))
    segments = (parse_segments(label_data.get("segments", []), clip.frames, clip.source) if edited
                else segments_from_values(values))
    report("phases")
    step = phase_step(clip.fps)
    need = max(min_frames(clip.fps), step * min_frames(clip.fps / step))
    phases, missing = None, None
    if clip.frames < need:
        missing = (f"phases missing: the clip has {clip.frames} frames ({clip.frames / clip.fps:.2f} s); "
                   f"local phases need at least {need} frames")
        notes.append(missing)
    else:
        phases = fit_phases(contacts, clip.fps, bone_speeds(points, ball, clip.fps))
        notes += list(phases.notes)
    return ClipAnalysis(clip, points, ball, solution, contacts, values, segments, edited, phases, notes, missing)


def phase_step(fps: float) -> int:
    """Every how many frames the phases are fitted: ~30 Hz (120 fps -> 4, 60 -> 2, 30 -> 1)."""
    return max(1, int(round(fps / PHASE_RATE_HZ)))


def fit_phases(contacts: np.ndarray, fps: float, speeds: np.ndarray) -> PhaseResult:
    """Local phases at ~30 Hz, mapped back to every frame of the clip.

    The fit's windows and filters are in seconds, so fitting every n-th frame of a 120 fps clip
    finds the same curves at an eighth of the cost and memory (docs/phases.md); the phase is then
    interpolated along its unwrapped angle, the other per-frame values linearly.
    """
    step = phase_step(fps)
    if step == 1:
        return fit_local_phases(contacts.astype(float), fps, speeds, bone_names=CONTACT_BONES)
    low = fit_local_phases(_pool(contacts.astype(float), step), fps / step, _pool(speeds, step),
                           bone_names=CONTACT_BONES)
    frames = len(contacts)
    at = np.arange(frames) / step  # clip frame -> fractional low-rate frame
    grid = np.arange(len(low.phase))

    def lerp(values):
        return np.stack([np.interp(at, grid, values[:, b]) for b in range(values.shape[1])], axis=1)

    turns = np.unwrap(low.phase * 2 * np.pi, axis=0) / (2 * np.pi)
    phase = np.mod(lerp(turns), 1.0)
    amplitude = np.maximum(lerp(low.amplitude), 0.0)
    angle = 2 * np.pi * phase
    vectors = amplitude[..., None] * np.stack([np.sin(angle), np.cos(angle)], axis=-1)
    return PhaseResult(phase=phase, amplitude=amplitude, frequency=lerp(low.frequency), vectors=vectors,
                       filtered=lerp(low.filtered), window=lerp(low.window) * step, fit_rmse=low.fit_rmse,
                       notes=list(low.notes),
                       bone_names=list(low.bone_names), fps=fps, params=None)


def _pool(values: np.ndarray, step: int) -> np.ndarray:
    """Every step-th frame, each the maximum over the frames around it: a ball bounce of 2 frames at
    120 fps would fall between picked frames; pooled it stays a contact."""
    before = step // 2
    padded = np.pad(values, [(before, step)] + [(0, 0)] * (values.ndim - 1), mode="edge")
    picked = len(range(0, len(values), step))
    out = padded[before::step][:picked].copy()
    for k in range(-before, step - before):
        np.maximum(out, padded[before + k::step][:picked], out=out)
    return out


def _finite_or_none(value: float, digits: int):
    value = float(value)
    return round(value, digits) if np.isfinite(value) else None


def sidecar_with_analysis(sidecar: dict, analysis: ClipAnalysis, contact_settings: ContactSettings) -> dict:
    """The sidecar's content updated with the analysis (user overrides and edited labels kept)."""
    out = dict(sidecar)
    stored = dict(out.get("contacts") or {})
    out["frames"] = analysis.clip.frames
    out["fps"] = analysis.clip.fps
    out["contacts"] = {
        "settings": contact_settings.to_json(),
        "floor_plane": [round(float(v), 6) for v in analysis.points.floor_plane],
        "intervals": {bone: intervals(analysis.contacts[:, k]) for k, bone in enumerate(CONTACT_BONES)},
        "overrides": stored.get("overrides", []),
    }
    ball = dict(out.get("ball") or {})
    if analysis.ball_solution is not None:
        sol = analysis.ball_solution
        ball.update({"source": ball.get("source", "auto"), "solved": True,
                     "events": [[int(f), kind, hand] for f, kind, hand in sol.events],
                     "unsolved": sol.unsolved, "notes": sol.notes})
    out["ball"] = ball
    out["labels"] = {"edited": analysis.labels_edited, "segments": [s.to_json() for s in analysis.segments]}
    ph = analysis.phases
    if ph is None:
        out["phases"] = {"bones": list(CONTACT_BONES), "missing": analysis.phases_missing}
        return out
    out["phases"] = {"bones": list(CONTACT_BONES),
                     "mean_frequency_hz": [_finite_or_none(_median(ph.frequency[:, b]), 4)
                                           for b in range(len(CONTACT_BONES))],
                     "fit_rmse": [_finite_or_none(x, 5) for x in ph.fit_rmse]}
    return out


def _median(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(np.median(finite)) if len(finite) else float("nan")  # no warning for a never-fitted bone


__all__ = ["ClipAnalysis", "analyze_clip", "sidecar_with_analysis", "bone_speeds", "LABELS"]
