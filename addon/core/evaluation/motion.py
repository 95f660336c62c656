"""One representation of a motion for the quality measures, from mocap (a clip analysis) or from
synthesis, and the per-motion measures on it (docs/evaluation.md).

Both sides go through the same body points (`contacts.body_points`: foot ends, palms) and the same
root frames (`motion_features.root_frames`), at 30 Hz, so mocap and network are measured alike.
The mocap's floor is its fitted plane; a synthesised motion's is the controller's floor.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from ..ball import BALL_RADIUS_M
from ..clip import Clip
from ..contacts import body_points
from ..features import FPS
from ..labels import LABELS
from ..motion_features import RootFrames, root_frames
from ..retime import picked_frames, resample
from ..skeleton import forward_kinematics
from . import metrics

TORSO_RADIUS_M = 0.13  # the torso capsule, hips to neck (the controller's `torso_radius`)
LEG_CLEARANCE_M = BALL_RADIUS_M  # a ball centre this close to a leg bone overlaps the leg
CONTACT_FAR_M = 0.10  # a catch or push with the palm this far from the ball's surface is far off it
HAND_NEAR_M = 0.15  # palm to ball surface: a hand this close may be what turns the ball round
FLOOR_CLEARANCE_M = BALL_RADIUS_M + 0.05  # a ball centre above this is off the floor
CONTACT_ON = 0.5  # predicted contacts and labels count from this value (the controller's threshold)
LEGS = (("upper_leg", "lower_leg"), ("lower_leg", "foot"))
SIDES = ("left", "right")


@dataclass
class Motion:
    name: str
    fps: float
    positions: np.ndarray  # (F, J, 3) world joint positions
    names: list
    parents: np.ndarray
    roles: dict
    feet: np.ndarray  # (F, 2, 3) foot ends
    foot_heights: np.ndarray  # (F, 2) above the floor
    palms: np.ndarray  # (F, 2, 3)
    planted: np.ndarray  # (F, 2) bool foot contacts
    hand_contact: np.ndarray  # (F, 2) bool
    dribbling: np.ndarray  # (F,) bool: the dribble label (mocap) or action value (network) is on
    ball: np.ndarray | None  # (F, 3), NaN where unknown
    ball_heights: np.ndarray | None  # (F,) above the floor
    hips_heights: np.ndarray  # (F,) above the lower foot end (a crouch, not a floor offset)
    root: RootFrames
    standing_hips: float  # hips height of the rest pose above its lower foot end

    @property
    def frames(self) -> int:
        return len(self.positions)

    @cached_property
    def root_velocity(self) -> np.ndarray:
        """(F, 2) the root's floor-plane velocity, 0.2 s-averaged (`metrics.smooth_velocity`)."""
        return metrics.smooth_velocity(self.root.position, self.fps)

    def joint(self, role: str) -> np.ndarray:
        return self.positions[:, self.names.index(self.roles[role])]


def _standing_hips(skeleton, roles) -> float:
    _, rest = forward_kinematics(skeleton.parents, np.tile([1.0, 0.0, 0.0, 0.0], (1, len(skeleton), 1)),
                                 skeleton.offsets[None])
    feet = [skeleton.index(roles.get(f"{s}_toe") or roles[f"{s}_foot"]) for s in SIDES]
    return float(rest[0, skeleton.index(roles["hips"]), 2] - rest[0, feet, 2].min())


def _motion(name, clip: Clip, positions, points, planted, hand_contact, labels, ball) -> Motion:
    floor_at = points.floor_at
    hips = positions[:, clip.skeleton.index(clip.roles["hips"])]
    known = None if ball is None else ~np.isnan(ball).any(axis=-1)
    return Motion(name=name, fps=clip.fps, positions=positions, names=list(clip.skeleton.names),
                  parents=np.asarray(clip.skeleton.parents), roles=clip.roles, feet=points.feet,
                  foot_heights=points.height(points.feet), palms=points.palms, planted=planted,
                  hand_contact=hand_contact, dribbling=labels[:, LABELS.index("dribble")] >= CONTACT_ON,
                  ball=ball,
                  ball_heights=None if ball is None else np.where(known, points.height(np.nan_to_num(ball)), np.nan),
                  hips_heights=hips[:, 2] - points.feet[..., 2].min(axis=1),
                  root=root_frames(positions, clip.skeleton.names, clip.roles, floor_at),
                  standing_hips=_standing_hips(clip.skeleton, clip.roles))


def motion_from_analysis(analysis, fps: float = FPS) -> Motion:
    """A mocap clip's analysis at `fps` (its frames picked, as the dataset builder does)."""
    clip = analysis.clip
    picks = picked_frames(clip, fps)
    low = resample(clip, fps)
    _, positions = forward_kinematics(low.skeleton.parents, low.rotations, low.translations)
    points = analysis.points
    points = replace(points, feet=points.feet[picks], palms=points.palms[picks],
                     palm_normals=points.palm_normals[picks], palm_velocity=points.palm_velocity[picks],
                     root=points.root[picks])
    ball = None if analysis.ball is None else analysis.ball[picks]
    return _motion(clip.name, low, positions, points, analysis.contacts[picks, :2],
                   analysis.contacts[picks, 2:4], analysis.label_values[picks], ball)


def motion_from_synthesis(synthesis, roles: dict, floor: float = 0.0) -> Motion:
    """A synthesised take, its contacts the network's predicted ones, on the controller's floor."""
    take = synthesis.take
    clip = Clip(take.name, take.skeleton, take.rotations, take.translations, take.fps, roles=roles)
    points = replace(body_points(clip), floor_plane=np.array([0.0, 0.0, floor]))
    contacts = take.contacts >= CONTACT_ON
    return _motion(take.name, clip, synthesis.positions, points, contacts[:, :2], contacts[:, 2:4], take.labels,
                   take.ball)


@dataclass
class Reference:
    """What the synthesised motion is measured against, from held-out mocap."""

    rest_heights: np.ndarray  # (2,) where a planted foot end rests above the floor
    jerk: float  # mean jerk, m/s^3
    jerk_peak: float  # the 99th percentile, m/s^3


def reference_from(motions: list[Motion]) -> Reference:
    heights = np.concatenate([m.foot_heights for m in motions])
    planted = np.concatenate([m.planted for m in motions])
    jerks = np.concatenate([metrics.jerk(m.positions, m.fps).ravel() for m in motions])
    return Reference(metrics.planted_heights(heights, planted), float(jerks.mean()),
                     float(np.percentile(jerks, 99)))


def _legs(m: Motion):
    a = [m.joint(f"{s}_{top}") for s in SIDES for top, _ in LEGS]
    b = [m.joint(f"{s}_{bottom}") for s in SIDES for _, bottom in LEGS]
    return np.stack(a, axis=1), np.stack(b, axis=1)


def ball_measures(m: Motion) -> dict:
    """Ball against hands and body: the palm-to-surface gap at every catch and push, the shares of
    frames with the ball inside the torso or a leg, and the mid-air reversals."""
    if m.ball is None or np.isnan(m.ball).all():
        return {}
    known = ~np.isnan(m.ball).any(axis=-1)
    ball = np.where(known[:, None], m.ball, 0.0)
    gap = metrics.hand_gap(ball, m.palms, BALL_RADIUS_M)
    at = metrics.contact_gaps(m.palms, m.ball, m.hand_contact, BALL_RADIUS_M)
    torso = metrics.inside_capsules(ball, m.joint("hips")[:, None], m.joint(_neck(m.roles))[:, None], TORSO_RADIUS_M)
    legs = metrics.inside_capsules(ball, *_legs(m), LEG_CLEARANCE_M)
    heights = np.where(known, m.ball_heights, 0.0)
    reversals = metrics.midair_reversals(heights, np.where(known, gap, 0.0), m.fps, BALL_RADIUS_M, HAND_NEAR_M)
    # The top of every bounce, where a dribbling hand meets the ball (lmp.md section 11: gap 0).
    tops = [i for i in metrics.turning_points(heights, m.fps, lowest=False)
            if heights[i] > FLOOR_CLEARANCE_M and m.dribbling[i]]
    return {"apex_gap_cm": 100 * float(np.mean(np.maximum(gap[tops], 0.0))) if tops else float("nan"),
            "apexes": len(tops),
            "contact_gap_cm": 100 * float(np.mean(at)) if len(at) else float("nan"),
            "contact_gap_max_cm": 100 * float(np.max(at)) if len(at) else float("nan"),
            # The mean is a few far events' (a hand predicting contact while the ball is at the other):
            # the typical event and how many are far.
            "contact_gap_median_cm": 100 * float(np.median(at)) if len(at) else float("nan"),
            "contact_far_pct": 100 * float(np.mean(at > CONTACT_FAR_M)) if len(at) else float("nan"),
            "contact_events": len(at),
            "ball_in_torso_pct": 100 * float(torso[known].mean()),
            "ball_in_leg_pct": 100 * float(legs[known].mean()),
            "midair_reversals": len(reversals),
            "reversals_per_min": len(reversals) / (m.frames / m.fps / 60.0)}


def _neck(roles: dict) -> str:
    return "neck" if "neck" in roles else "head"


@dataclass
class Posture:
    """What the posture checks look at, per frame."""

    upper_arms: np.ndarray  # (F, 2, 3) shoulder to elbow in the root frame, left then right
    trunk_tilt: np.ndarray  # (F,) degrees hips-to-neck leans from vertical
    knee_flexion: np.ndarray  # (F, 2) degrees


def posture(m: Motion) -> Posture:
    frames = np.arange(m.frames)
    arms = np.stack([m.joint(f"{s}_forearm") - m.joint(f"{s}_upper_arm") for s in SIDES], axis=1)
    knees = np.stack([metrics.bend_angles(m.joint(f"{s}_upper_leg"), m.joint(f"{s}_lower_leg"), m.joint(f"{s}_foot"))
                      for s in SIDES], axis=1)
    return Posture(m.root.dirs_to_local(frames, arms), metrics.tilt_from_vertical(m.joint("hips"), m.joint(_neck(m.roles))),
                   knees)


def posture_measures(m: Motion) -> dict:
    """The T-pose-like and crouch-collapse checks and their margins."""
    p = posture(m)
    level = (metrics.arm_elevations(p.upper_arms) < metrics.TPOSE_ARM_DEG).all(axis=1)
    crouch = metrics.crouch_collapse(m.hips_heights, m.standing_hips, p.trunk_tilt, p.knee_flexion, m.fps)
    return {"tpose_pct": 100 * float(metrics.tpose_frames(p.upper_arms, m.fps).mean()),
            "arms_level_deg": float(metrics.arm_elevations(p.upper_arms).max(axis=1).min()),
            "arms_level_s": metrics.longest_run(level) / m.fps,
            "tpose_closest_deg": float(metrics.tpose_deviation(p.upper_arms).min()),
            "crouch_pct": 100 * float(crouch.mean()),
            "lowest_hips_ratio": float(m.hips_heights.min() / m.standing_hips),
            "stooped_s": metrics.longest_run(metrics.stooped(p.trunk_tilt, p.knee_flexion)) / m.fps}


def body_measures(m: Motion, ref: Reference | None) -> dict:
    """Feet, smoothness, skeleton and posture checks of one motion."""
    jerk = metrics.jerk(m.positions, m.fps)
    rest = ref.rest_heights if ref is not None else metrics.planted_heights(m.foot_heights, m.planted)
    out = {"skating_m_s": metrics.skating(m.feet, m.foot_heights, m.fps),
           "penetration_cm": 100 * metrics.penetration(m.foot_heights),
           "float_cm": 100 * metrics.planted_float(m.foot_heights, m.planted, np.nan_to_num(rest)),
           "planted_toe_cm": 100 * float(np.nanmean(metrics.planted_heights(m.foot_heights, m.planted))),
           "jerk": float(jerk.mean()), "jerk_peak": float(np.percentile(jerk, 99)),
           "bone_length_var_pct": 100 * metrics.bone_length_variation(m.positions, m.parents),
           **posture_measures(m)}
    rises = metrics.start_rises(np.linalg.norm(m.root_velocity, axis=-1), m.fps)
    if rises:
        out["start_rise_s"] = float(np.mean(rises))
    if ref is not None:
        out["jerk_ratio"] = out["jerk"] / ref.jerk
        out["jerk_peak_ratio"] = out["jerk_peak"] / ref.jerk_peak
    return out


def pose_features(m: Motion) -> np.ndarray:
    """(F, J * 3) joint positions in the root frame (on the floor under the hips, facing forward),
    divided by sqrt(J): a distance between two rows is the joints' RMS distance."""
    frames = np.arange(m.frames)
    joints = m.positions.shape[1]
    return m.root.to_local(frames, m.positions).reshape(m.frames, -1) / np.sqrt(joints)
