"""The evaluation harness: a bundle over control presets x styles x seeds, measured against
held-out mocap (docs/evaluation.md). Numpy only; `courtside evaluate` writes the report.

Held-out clips are split by clip: by default the bundle's own validation clips, which it never
trained on. The mocap is read from a temporary copy, so nothing is ever written beside it.
"""
from __future__ import annotations

import math
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..analysis import analyze_clip
from ..contacts import body_points
from ..errors import CourtsideError
from ..features import FPS
from ..library import find_mocap, load_clip
from ..mirror import mirror_clip
from ..motion_features import root_frames
from ..retime import resample
from ..runtime.channels import COLUMN, MOVE
from ..runtime.rig import skeleton_for_bundle
from ..runtime.settings import ControllerSettings
from ..skeleton import forward_kinematics
from ..styles import Style
from ..synthesis import synthesize
from . import metrics
from .motion import (Motion, Reference, ball_measures, body_measures, motion_from_analysis, motion_from_synthesis,
                     pose_features, reference_from)

NO_STYLE = Style(name="none")
SHOT_ON = 0.5  # the shoot button counts as pressed from this value
SHOT_KNEE_DIP_M = 0.05  # hips this much lower before the release: the knees dipped
LOST_BALL_GAP_CM = 10.0  # a run whose palm misses the ball by this much at its bounce tops (mean) has lost it


@dataclass
class Mocap:
    """Held-out mocap (the reference values) and the training poses (pose plausibility)."""

    held_out: list  # Motion per held-out clip
    reference: Reference
    measures: dict  # the held-out clips' own measures, averaged
    training_poses: np.ndarray | None  # (N, J * 3) root-frame poses, original and mirrored
    held_out_nearest: float  # mean nearest-training-pose distance of the held-out poses (m)
    clip_names: list = field(default_factory=list)
    trained_on: list = field(default_factory=list)
    notes: list = field(default_factory=list)


def _stem(name: str) -> str:
    return Path(str(name)).stem


def _copied(folder: Path, names: list, tmp: Path) -> list:
    files = {p.stem: p for p in find_mocap([folder])}
    out = []
    for name in names:
        if name in files:
            target = tmp / files[name].name
            shutil.copy2(files[name], target)
            out.append(target)
    return out


def _joint_positions(clip) -> np.ndarray:
    low = resample(clip, FPS)
    return forward_kinematics(low.skeleton.parents, low.rotations, low.translations)[1]


def load_mocap(library, bundle, held_out_names=None) -> Mocap:
    """Held-out clips from `library` (a folder of mocap): `held_out_names`, else the bundle's
    validation clips; the training poses are the bundle's other training clips found there."""
    library = Path(library)
    dataset = bundle.metadata.get("dataset") or {}
    trained = [_stem(c) for c in dataset.get("clips") or [] if c]
    names = list(held_out_names or dataset.get("validation_clips") or [])
    available = {p.stem for p in find_mocap([library])}
    notes = []
    if not names:
        names = sorted(available - set(trained))
        notes.append("the bundle names no validation clips: held out are the library's clips it did not train on")
    missing = [n for n in names if n not in available]
    if missing:
        raise CourtsideError(f"held-out clips not in the library: {', '.join(missing)}", library)
    if not names:
        raise CourtsideError("no held-out clips: every clip of the library trained the bundle; name some", library)
    leaked = sorted(set(names) & (set(trained) - set(dataset.get("validation_clips") or [])))
    if leaked:
        notes.append(f"held-out clips the bundle trained on: {', '.join(leaked)}")
    training = [n for n in trained if n not in set(names)]
    with tempfile.TemporaryDirectory(prefix="courtside_eval_") as tmp:
        held = [motion_from_analysis(analyze_clip(load_clip(p, use_sidecar=False)))
                for p in _copied(library, names, Path(tmp))]
        poses = []
        for path in _copied(library, training, Path(tmp)):
            clip = load_clip(path, use_sidecar=False)
            for variant in (clip, mirror_clip(clip)):
                poses.append(_pose_rows(variant))
    reference = reference_from(held)
    per_clip = [{**body_measures(m, reference), **ball_measures(m)} for m in held]
    measures = _mean(per_clip)
    measures["skating_ratio"] = 1.0  # (the runs' skating is measured against this mean)
    for key, pick in (("arms_level_deg", min), ("lowest_hips_ratio", min), ("arms_level_s", max),
                      ("tpose_closest_deg", min), ("stooped_s", max)):
        measures[key] = float(pick(row[key] for row in per_clip))  # as the runs' summary: the worst clip
    train = np.concatenate(poses) if poses else None
    nearest = float("nan")
    if train is not None and train.shape[1] == held[0].positions.shape[1] * 3:
        nearest = float(np.mean([metrics.nearest_distances(pose_features(m), train).mean() for m in held]))
        measures.update(pose_nearest_cm=100 * nearest, plausibility=1.0)
    return Mocap(held, reference, measures, train, nearest, names, training, notes)


def _pose_rows(clip) -> np.ndarray:
    """A training clip's poses as `motion.pose_features` gives them, on the clip's fitted floor."""
    positions = _joint_positions(clip)
    root = root_frames(positions, clip.skeleton.names, clip.roles, body_points(clip).floor_at)
    local = root.to_local(np.arange(len(positions)), positions).reshape(len(positions), -1)
    return local / np.sqrt(positions.shape[1])


def _mean(rows: list) -> dict:
    keys = {k for r in rows for k in r}
    out = {}
    for k in sorted(keys):
        values = [r[k] for r in rows if k in r and r[k] is not None and np.isfinite(r[k])]
        out[k] = float(np.mean(values)) if values else float("nan")
    return out


# -- control following -----------------------------------------------------------------------------

def commanded(values: np.ndarray, settings: ControllerSettings, fps: float = FPS):
    """What the controls ask for, frame by frame (the trajectory stage's target): the heading (F,)
    (the turn rate integrated from a start facing of 0) and the travel velocity (F, 2), world."""
    heading = np.cumsum(values[:, COLUMN["turn"]] * settings.turn_rate / fps)
    move = values[:, MOVE]
    norm = np.linalg.norm(move, axis=-1)
    direction = move / np.maximum(norm, 1e-9)[:, None]
    sprint = np.clip(values[:, COLUMN["sprint"]], 0.0, 1.0)
    speed = np.minimum(norm, 1.0) * (settings.walk_speed + sprint * (settings.sprint_speed - settings.walk_speed))
    c, s = np.cos(heading), np.sin(heading)
    velocity = np.stack([c * direction[:, 0] - s * direction[:, 1], s * direction[:, 0] + c * direction[:, 1]],
                        axis=-1) * speed[:, None]
    return heading, velocity


def control_measures(m: Motion, values: np.ndarray, settings: ControllerSettings) -> dict:
    heading, velocity = commanded(values, settings, m.fps)
    realised = m.root_velocity
    steps = metrics.step_responses(velocity, realised, m.fps)
    # A step never reached counts as its whole window: a lower bound of the response time.
    t90 = [s["t90"] if s["t90"] is not None else s["window_s"] for s in steps]
    yaw = np.unwrap(m.root.yaw)
    facing_error = metrics.wrap_angle(yaw - heading)
    # Turned the wrong way round, the facing ends where it should but the turn is off by a full turn.
    turn_error = math.degrees(abs((yaw[-1] - yaw[0]) - (heading[-1] - heading[0])))
    return {"turn_error_deg": turn_error,"velocity_rmse_m_s": metrics.rmse(realised - velocity),
            "facing_rmse_deg": math.degrees(metrics.rmse(facing_error)),
            "commanded_m": float(np.linalg.norm(velocity, axis=-1).sum() / m.fps),
            "travelled_m": float(np.linalg.norm(np.diff(m.root.position[:, :2], axis=0), axis=-1).sum()),
            "t90_s": float(np.mean(t90)) if t90 else float("nan"),
            "t90_max_s": float(np.max(t90)) if t90 else float("nan"), "move_steps": len(steps)}


def shot_measures(m: Motion, values: np.ndarray, ball_free: np.ndarray) -> dict:
    """For a preset that shoots: the release (first free ball once shoot is pressed) and the form."""
    pressed = np.flatnonzero(values[:, COLUMN["shoot"]] >= SHOT_ON)
    if len(pressed) == 0:
        return {}
    free = np.flatnonzero(ball_free[pressed[0]:])
    if len(free) == 0:
        return {"shot_released": 0.0, "shot_ok": 0.0}
    release = int(pressed[0] + free[0])
    form = metrics.shot_form(m.palms[..., 2], m.joint("head")[:, 2], m.hips_heights, release, m.fps)
    ok = form["hands_above_head_m"] > 0 and form["knee_dip_m"] >= SHOT_KNEE_DIP_M
    return {"shot_released": 1.0, "hands_above_head_cm": 100 * form["hands_above_head_m"],
            "knee_dip_cm": 100 * form["knee_dip_m"], "shot_ok": float(ok)}


# -- the runs --------------------------------------------------------------------------------------

@dataclass
class Run:
    preset: str
    style: str
    seed: int
    measures: dict
    motion: Motion
    take: object  # the core.take.Take (for contact sheets)
    commanded_velocity: np.ndarray
    realised_velocity: np.ndarray


def roles_for(bundle, skeleton) -> dict:
    from ..roles import detect_roles

    roles = dict((bundle.metadata.get("skeleton") or {}).get("roles") or {})
    return roles if "hips" in roles else {**detect_roles(skeleton), **roles}


def evaluate_runs(bundle, presets: list, styles: list, seeds: int, seconds: float | None, mocap: Mocap,
                  progress=None) -> list[Run]:
    """Every preset (ControlCurves) x style (Style, NO_STYLE among them) x seed. A style without
    noise is deterministic: it runs once and its seeds are that one run."""
    settings = ControllerSettings()
    skeleton = skeleton_for_bundle(bundle)
    roles = roles_for(bundle, skeleton)
    runs = []
    for curves in presets:
        length = curves.duration if seconds is None else min(seconds, curves.duration)
        values = curves.frames(FPS, length)
        for style in styles:
            for k in range(1 if style.deterministic else seeds):
                styled = style if style.deterministic else style.with_seed(style.seed + k)
                synthesis = synthesize(bundle, curves, length, styled, skeleton, settings)
                m = motion_from_synthesis(synthesis, roles, settings.floor)
                measures = {**body_measures(m, mocap.reference), **ball_measures(m),
                            **control_measures(m, values, settings), **shot_measures(m, values, synthesis.ball_free)}
                measures["skating_ratio"] = measures["skating_m_s"] / mocap.measures["skating_m_s"]
                if mocap.training_poses is not None and mocap.training_poses.shape[1] == m.positions.shape[1] * 3:
                    nearest = metrics.nearest_distances(pose_features(m), mocap.training_poses).mean()
                    measures["pose_nearest_cm"] = 100 * float(nearest)
                    measures["plausibility"] = float(nearest) / mocap.held_out_nearest
                _, cmd_v = commanded(values, settings)
                runs.append(Run(curves.name, style.name, styled.seed, measures, m, synthesis.take, cmd_v,
                                m.root_velocity))
                if progress:
                    progress(f"{curves.name} / {style.name} / seed {styled.seed}")
    return runs


def group_measures(runs: list[Run]) -> dict:
    """(preset, style) -> the seeds' mean measures, their diversity and the ratios to no style."""
    groups = {}
    for run in runs:
        groups.setdefault((run.preset, run.style), []).append(run)
    out = {}
    for key, members in groups.items():
        row = _mean([r.measures for r in members])
        row["diversity_cm"] = 100 * metrics.seed_diversity([r.motion.positions for r in members])
        # ... and of the body about its root: the style's own variety, not where the seeds went
        row["pose_diversity_cm"] = 100 * metrics.seed_diversity(
            [r.motion.root.to_local(np.arange(r.motion.frames), r.motion.positions) for r in members])
        row["seeds"] = len(members)
        out[key] = row
    for (preset, style), row in out.items():
        base = out.get((preset, NO_STYLE.name))
        for k in ("velocity_rmse_m_s", "facing_rmse_deg", "t90_s"):
            if base is not None and base.get(k, 0) and np.isfinite(base.get(k, np.nan)):
                row[f"{k}_vs_none"] = row.get(k, np.nan) / base[k]
    return out


def summary(runs: list[Run], groups: dict) -> dict:
    """The headline numbers: means over every run, and the worst run for each check."""
    rows = [r.measures for r in runs]
    mean = _mean(rows)

    def worst(key, pick=max):
        values = [r[key] for r in rows if key in r and np.isfinite(r[key])]
        return float(pick(values)) if values else float("nan")

    styled = [g for (_, style), g in groups.items() if style != NO_STYLE.name]
    out = dict(mean)
    # How many runs lose the ball, and the shot's form in the runs that still have it to shoot.
    kept = [r for r in rows if not r.get("apex_gap_cm", 0.0) > LOST_BALL_GAP_CM]
    shots = [r for r in rows if "shot_ok" in r]
    kept_shots = [r for r in kept if "shot_ok" in r]
    out["lost_ball_pct"] = 100.0 * (len(rows) - len(kept)) / len(rows) if rows else float("nan")
    out["shot_ok_pct"] = 100.0 * float(np.mean([r["shot_ok"] for r in shots])) if shots else float("nan")
    out["shot_ok_kept_pct"] = 100.0 * float(np.mean([r["shot_ok"] for r in kept_shots])) if kept_shots else float("nan")
    # The margins of the posture checks: the worst run, not the mean.
    out.update({"arms_level_deg": worst("arms_level_deg", min), "lowest_hips_ratio": worst("lowest_hips_ratio", min),
                "arms_level_s": worst("arms_level_s"), "tpose_closest_deg": worst("tpose_closest_deg", min),
                "stooped_s": worst("stooped_s"),
                "tpose_pct_max": worst("tpose_pct"), "crouch_pct_max": worst("crouch_pct"),
                "ball_in_leg_pct_max": worst("ball_in_leg_pct"), "midair_reversals_total": float(
                    sum(r.get("midair_reversals", 0) for r in rows)),
                "skating_ratio_max": worst("skating_ratio"), "t90_max_s": worst("t90_max_s"),
                "shot_ok_min": worst("shot_ok", min),
                "diversity_cm": float(np.mean([g["diversity_cm"] for g in styled])) if styled else float("nan"),
                "pose_diversity_cm": float(np.mean([g["pose_diversity_cm"] for g in styled])) if styled else float("nan"),
                "velocity_rmse_vs_none_max": float(np.nanmax([g.get("velocity_rmse_m_s_vs_none", np.nan)
                                                              for g in styled])) if styled else float("nan")})
    return out
