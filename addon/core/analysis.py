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
                       foot_contacts, intervals)
from .errors import CourtsideError
from .labels import LABELS, Segment, auto_labels, parse_segments, segments_from_values, values_from_segments
from .phases import PhaseResult, fit_local_phases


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
    phases: PhaseResult
    notes: list[str] = field(default_factory=list)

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
                 ball_settings: BallSettings | None = None) -> ClipAnalysis:
    sidecar = sidecar or {}
    stored = sidecar.get("contacts") or {}
    contact_settings = contact_settings or ContactSettings.from_json(stored.get("settings"))
    ball_settings = ball_settings or BallSettings()
    points = body_points(clip, contact_settings)
    notes = []
    ball, solution = _ball_track(clip, points, ball_settings)
    if solution is not None:
        notes += [f"ball not solved over frames {s}-{e}" for s, e in solution.unsolved] + solution.notes
    contacts = np.zeros((clip.frames, len(CONTACT_BONES)), dtype=bool)
    contacts[:, :2] = foot_contacts(points, clip.fps, contact_settings)
    if ball is not None:
        if solution is None and np.isnan(ball).any():
            contacts[:, 2:] = ball_contacts(points, ball, contact_settings, clip.source)  # raises, naming frames
        known = ~np.isnan(ball).any(axis=-1)
        filled = np.where(known[:, None], ball, 1e6)  # unknown ball: far away, no contact
        contacts[:, 2:] = ball_contacts(points, filled, contact_settings, clip.source) & known[:, None]
    contacts = apply_overrides(contacts, stored.get("overrides", []), clip.source)
    under = points.root if ball is None else np.where(np.isnan(ball), points.root, ball)
    values = auto_labels(points.root, ball, contacts[:, 2:4], clip.fps, points.floor_at(under))
    label_data = sidecar.get("labels") or {}
    edited = bool(label_data.get("edited"))
    segments = (parse_segments(label_data.get("segments", []), clip.frames, clip.source) if edited
                else segments_from_values(values))
    phases = fit_local_phases(contacts.astype(float), clip.fps, bone_speeds(points, ball, clip.fps),
                              bone_names=CONTACT_BONES)
    notes += list(getattr(phases, "notes", []))
    return ClipAnalysis(clip, points, ball, solution, contacts, values, segments, edited, phases, notes)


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
    out["phases"] = {"bones": list(CONTACT_BONES),
                     "mean_frequency_hz": [round(float(np.nanmedian(ph.frequency[:, b])), 4)
                                           for b in range(len(CONTACT_BONES))],
                     "fit_rmse": [round(float(x), 5) for x in ph.fit_rmse]}
    return out


__all__ = ["ClipAnalysis", "analyze_clip", "sidecar_with_analysis", "bone_speeds", "LABELS"]
