"""Per-frame contacts of the five contact bones: left foot, right foot, left hand, right hand, ball.

Without collision geometry (lmp.md section 1): a foot is in contact when its end is near the
floor and slow; a hand when the ball centre is within ball radius + margin of the palm; the ball
when its centre is within radius + margin of the floor. The floor is estimated per clip from the
feet. User overrides (force on / off over a frame range) are applied last, so they survive every
recomputation.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from . import quat
from .ball import BALL_RADIUS_M
from .clip import Clip
from .errors import CourtsideError
from .roles import classify, missing_roles
from .skeleton import forward_kinematics

CONTACT_BONES = ("left_foot", "right_foot", "left_hand", "right_hand", "ball")
FLOOR_PERCENTILE = 2.0
MIN_FRAMES = 2  # velocities need two frames; core.analysis asks for the phase fit's minimum
# Where a held ball sits on a hand with finger bases (docs/ball.md, measured on tracked-ball mocap):
# its centre is out along the palm normal by one radius plus the finger pads it rests on, and
# forward of the wrist / toward the thumb by these multiples of the wrist-knuckle distance.
PAD_THICKNESS_M = 0.025
HELD_ALONG_KNUCKLES = 1.6
HELD_TOWARD_THUMB = 1.05


@dataclass
class ContactSettings:
    """Thresholds; defaults follow the reference code (sphere radius 0.075 m, 1 m/s, 0.1 m palm)."""

    foot_height: float = 0.075  # metres above the floor, for the foot end
    foot_speed: float = 1.0  # m/s
    hand_offset: float = 0.1  # palm centre along the hand bone, metres
    hand_margin: float = 0.05  # ball surface to palm, metres
    ball_radius: float = BALL_RADIUS_M
    ball_margin: float = 0.03  # ball surface to floor, metres
    foot_gap_s: float = 0.1  # a foot lifting for less than this stays in contact (marker noise)
    foot_min_s: float = 0.05  # a touch shorter than this is not a contact

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict | None, source=None) -> "ContactSettings":
        """Thresholds from a sidecar or the command line; each a finite number in [0, 100], else an
        error naming it (a NaN threshold would silently mean "never in contact")."""
        if data is not None and not isinstance(data, dict):
            raise CourtsideError(f"contact settings must be an object of thresholds, got {type(data).__name__}",
                                 source)
        known = {}
        for k, v in (data or {}).items():
            if k not in cls.__dataclass_fields__:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= 100.0:
                raise CourtsideError(f"contact setting {k} must be a finite number from 0 to 100, got {v!r}", source)
            known[k] = float(v)
        return cls(**known)


@dataclass
class BodyPoints:
    """World points the contacts are measured at, (F, 2, 3) each: [left, right]."""

    feet: np.ndarray
    palms: np.ndarray  # where the ball touches the hand
    palm_normals: np.ndarray  # unit, out of the palm: a held ball's centre is palms + radius * normal
    palm_velocity: np.ndarray
    root: np.ndarray  # (F, 3) hips
    floor_plane: np.ndarray  # (a, b, c): the floor is z = a x + b y + c
    measured_normals: bool = False  # palm normals from finger bases, not the hand-bone fallback
    fingertips: np.ndarray | None = None  # (F, 2, 3) the last finger joint (a thrown ball leaves from here)
    fps: float = 30.0

    @property
    def tip_velocity(self) -> np.ndarray:
        """(F, 2, 3) velocity of the fingertips (the palms' where the skeleton has no finger joints)."""
        return self.palm_velocity if self.fingertips is None else np.gradient(self.fingertips, axis=0) * self.fps

    def held_ball(self, radius: float) -> np.ndarray:
        """(F, 2, 3) centre of a ball held in each hand."""
        return self.palms + radius * self.palm_normals

    def floor_at(self, points: np.ndarray) -> np.ndarray:
        """Floor height under points (..., 2 or 3)."""
        a, b, c = self.floor_plane
        return a * points[..., 0] + b * points[..., 1] + c

    def height(self, points: np.ndarray) -> np.ndarray:
        """Height of points (..., 3) above the floor."""
        return points[..., 2] - self.floor_at(points)

    @property
    def floor(self) -> float:
        """Floor height under the average root position (for display)."""
        return float(self.floor_at(self.root.mean(axis=0)))


def fit_floor(feet: np.ndarray, fps: float) -> np.ndarray:
    """Floor plane (a, b, c) through the planted feet.

    Capture volumes are often calibrated slightly tilted (CMU 06_02 climbs 8 cm over its walk), so
    a level floor at one height would miss contacts at one end. The plane is fitted to the lower
    foot of each frame where it is slow, dropping points well above it (lifted feet) and refitting;
    with little horizontal travel it is level.
    """
    low = np.argmin(feet[..., 2], axis=1)
    pts = feet[np.arange(len(feet)), low]
    speed = np.linalg.norm(np.gradient(feet, axis=0), axis=-1)[np.arange(len(feet)), low] * fps
    cand = pts[speed < 0.5] if np.sum(speed < 0.5) >= 10 else pts
    level = np.array([0.0, 0.0, float(np.percentile(cand[:, 2], FLOOR_PERCENTILE))])
    span = np.ptp(cand[:, :2], axis=0).max() if len(cand) else 0.0
    if span < 1.0:
        return level
    keep = np.ones(len(cand), dtype=bool)
    plane = level
    for _ in range(4):
        A = np.column_stack([cand[keep, 0], cand[keep, 1], np.ones(keep.sum())])
        plane = np.linalg.lstsq(A, cand[keep, 2], rcond=None)[0]
        resid = cand[:, 2] - (cand[:, :2] @ plane[:2] + plane[2])
        keep = resid < 0.02
        if keep.sum() < 10:
            return level
    # The plane should sit under the feet: lower it to the low percentile of the residuals.
    resid = cand[:, 2] - (cand[:, :2] @ plane[:2] + plane[2])
    plane[2] += float(np.percentile(resid, FLOOR_PERCENTILE))
    return plane if np.hypot(plane[0], plane[1]) < 0.1 else level  # steeper than ~6 degrees: not a floor


def _first_child_direction(clip: Clip, joint: int) -> np.ndarray:
    """Rest direction (joint-local, since rest rotations are identity) towards the fingers."""
    sk = clip.skeleton
    stack = list(sk.children(joint))
    while stack:
        child = stack.pop(0)
        if np.linalg.norm(sk.offsets[child]) > 1e-6:
            return sk.offsets[child] / np.linalg.norm(sk.offsets[child])
        stack.extend(sk.children(child))
    tail = sk.tails[joint]
    if not np.isnan(tail[0]) and np.linalg.norm(tail) > 1e-6:
        return tail / np.linalg.norm(tail)
    parent_dir = sk.offsets[joint]
    return parent_dir / max(np.linalg.norm(parent_dir), 1e-9)


_FK_BLOCK = 16384  # frames per forward-kinematics step: memory bounded whatever the clip's length


def _world_of(clip: Clip, joints: list[int]):
    """(global rotations (F, K, 4), positions (F, K, 3)) of `joints` only, a block of frames at a time."""
    parents = clip.skeleton.parents
    g_rot = np.empty((clip.frames, len(joints), 4))
    g_pos = np.empty((clip.frames, len(joints), 3))
    for s in range(0, clip.frames, _FK_BLOCK):
        e = min(s + _FK_BLOCK, clip.frames)
        rot, pos = forward_kinematics(parents, clip.rotations[s:e], clip.translations[s:e])
        g_rot[s:e], g_pos[s:e] = rot[:, joints], pos[:, joints]
    return g_rot, g_pos


def check_length(clip: Clip, need: int = MIN_FRAMES) -> None:
    """A clip too short for velocities (np.gradient needs 2 frames) or the analysis windows: a named error."""
    if clip.frames < need:
        raise CourtsideError(f"clip is too short to analyse: {clip.frames} frame{'s' * (clip.frames != 1)} "
                             f"({clip.frames / clip.fps:.3f} s at {clip.fps:g} fps); at least {need} are needed",
                             clip.source)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def finger_bases(names, parents, hand: int) -> tuple[int, int] | None:
    """(index, pinky) base joints under `hand` (the ones nearest the hand), or None."""
    found = {}
    for j in range(len(names)):
        depth, p = 0, j
        while p >= 0 and p != hand:
            p, depth = parents[p], depth + 1
        if p != hand or classify(names[j])[1] != "finger":
            continue
        key = names[j].lower()
        for finger, words in (("index", ("index",)), ("pinky", ("pinky", "little"))):
            if any(w in key for w in words) and depth < found.get(finger, (1 << 30, 0))[0]:
                found[finger] = (depth, j)
    if "index" in found and "pinky" in found:
        return found["index"][1], found["pinky"][1]
    return None


def finger_tip(names, parents, hand: int) -> int | None:
    """The deepest finger joint under `hand` along its middle (else index, else any) finger, or None."""
    best = {}
    for j in range(len(names)):
        depth, p = 0, j
        while p >= 0 and p != hand:
            p, depth = parents[p], depth + 1
        if p != hand or classify(names[j])[1] != "finger":
            continue
        key = names[j].lower()
        finger = "middle" if "middle" in key else "index" if "index" in key else "any"
        if depth > best.get(finger, (-1, 0))[0]:
            best[finger] = (depth, j)
    for finger in ("middle", "index", "any"):
        if finger in best:
            return best[finger][1]
    return None


def palm_frames(wrist, index, pinky, left: bool, ball_radius: float):
    """(contact point, normal) of a hand from its wrist and index / pinky bases, (F, 3) each.

    The normal (index - wrist) x (pinky - wrist) points out of a right palm; mirrored for the left.
    """
    normal = _unit(np.cross(index - wrist, pinky - wrist) * (-1.0 if left else 1.0))
    knuckles = 0.5 * (index + pinky) - wrist
    reach = np.linalg.norm(knuckles, axis=-1, keepdims=True)
    along = knuckles / np.maximum(reach, 1e-9)
    thumb = index - pinky
    thumb = _unit(thumb - np.sum(thumb * along, -1, keepdims=True) * along
                  - np.sum(thumb * normal, -1, keepdims=True) * normal)
    centre = (wrist + reach * (HELD_ALONG_KNUCKLES * along + HELD_TOWARD_THUMB * thumb)
              + (ball_radius + PAD_THICKNESS_M) * normal)
    return centre - ball_radius * normal, normal


def hand_bone_frames(wrist, toward_fingers, settings: ContactSettings):
    """Fallback without finger bases: the palm `hand_offset` along the hand bone, the normal the
    direction across the bone nearest straight down (a dribbling palm faces the floor)."""
    down = np.array([0.0, 0.0, -1.0])
    normal = down - np.sum(down * toward_fingers, -1, keepdims=True) * toward_fingers
    flat = np.linalg.norm(normal, axis=-1) < 1e-6  # bone pointing straight down: any horizontal normal
    normal[flat] = np.array([1.0, 0.0, 0.0])
    return wrist + settings.hand_offset * toward_fingers, _unit(normal)


def _assemble(feet, palms, normals, root, fps: float, measured: bool, tips=None) -> BodyPoints:
    return BodyPoints(feet=feet, palms=palms, palm_normals=normals, palm_velocity=np.gradient(palms, axis=0) * fps,
                      root=root, floor_plane=fit_floor(feet, fps), measured_normals=measured, fingertips=tips,
                      fps=fps)


def body_points(clip: Clip, settings: ContactSettings = ContactSettings()) -> BodyPoints:
    missing = missing_roles(clip.roles)
    if missing:
        raise CourtsideError(f"bone roles missing: {', '.join(missing)} (set them in the clip's roles)",
                             clip.source)
    check_length(clip)
    sk = clip.skeleton
    toes = [sk.index(clip.roles.get(f"{side}_toe") or clip.roles[f"{side}_foot"]) for side in ("left", "right")]
    hands = [sk.index(clip.roles[f"{side}_hand"]) for side in ("left", "right")]
    hips = sk.index(clip.roles["hips"])
    fingers = [finger_bases(sk.names, sk.parents, h) for h in hands]
    extra = [j for pair in fingers if pair for j in pair]
    tips = [finger_tip(sk.names, sk.parents, h) for h in hands]
    tips = tips if all(t is not None for t in tips) else []
    g_rot, g_pos = _world_of(clip, toes + hands + [hips] + extra + tips)
    feet, palms, normals = [], [], []
    for k, j in enumerate(toes):
        tail = sk.tails[j]
        if np.isnan(tail[0]):  # no End Site: the toe (or foot) joint itself
            feet.append(g_pos[:, k])
        else:
            feet.append(g_pos[:, k] + quat.rotate(g_rot[:, k], tail))
    column = 5
    for k, h in enumerate(hands):
        if fingers[k]:
            palm, normal = palm_frames(g_pos[:, 2 + k], g_pos[:, column], g_pos[:, column + 1], k == 0,
                                       settings.ball_radius)
            column += 2
        else:
            along = quat.rotate(g_rot[:, 2 + k], _first_child_direction(clip, h))
            palm, normal = hand_bone_frames(g_pos[:, 2 + k], along, settings)
        palms.append(palm)
        normals.append(normal)
    return _assemble(np.stack(feet, axis=1), np.stack(palms, axis=1), np.stack(normals, axis=1), g_pos[:, 4],
                     clip.fps, all(fingers), g_pos[:, -2:] if tips else None)


def body_points_from_positions(positions: np.ndarray, names, parents, fps: float,
                               settings: ContactSettings = ContactSettings()) -> BodyPoints:
    """BodyPoints straight from joint world positions (F, J, 3) with joint names and parents."""
    positions = np.asarray(positions, dtype=np.float64)
    parents = np.asarray(parents)
    kinds = [classify(n) for n in names]

    def first(side, *roles):
        for role in roles:
            for j, kind in enumerate(kinds):
                if kind == (side, role):
                    return j
        raise CourtsideError(f"no {side or ''} {'/'.join(roles)} joint among the positions' names")

    hips = next((j for j, p in enumerate(parents) if p < 0), None)
    feet, palms, normals, measured = [], [], [], []
    for side in ("left", "right"):
        feet.append(positions[:, first(side, "toe", "foot")])
        hand = first(side, "hand")
        pair = finger_bases(names, parents, hand)
        measured.append(pair is not None)
        if pair:
            palm, normal = palm_frames(positions[:, hand], positions[:, pair[0]], positions[:, pair[1]],
                                       side == "left", settings.ball_radius)
        else:
            child = next((j for j, p in enumerate(parents) if p == hand), None)
            if child is None:
                raise CourtsideError(f"the {side} hand has no child joint to point the palm")
            palm, normal = hand_bone_frames(positions[:, hand], _unit(positions[:, child] - positions[:, hand]),
                                            settings)
        palms.append(palm)
        normals.append(normal)
    tips = [finger_tip(names, parents, first(side, "hand")) for side in ("left", "right")]
    return _assemble(np.stack(feet, axis=1), np.stack(palms, axis=1), np.stack(normals, axis=1),
                     positions[:, hips], fps, all(measured),
                     positions[:, tips] if all(t is not None for t in tips) else None)


def foot_contacts(points: BodyPoints, fps: float, settings: ContactSettings = ContactSettings()) -> np.ndarray:
    """(F, 2) bool: foot end below floor + height threshold and slower than the speed threshold."""
    speed = np.linalg.norm(np.gradient(points.feet, axis=0), axis=-1) * fps
    height = points.height(points.feet)
    raw = (height < settings.foot_height) & (speed < settings.foot_speed)
    gap, shortest = int(round(settings.foot_gap_s * fps)), int(round(settings.foot_min_s * fps))
    return np.stack([debounce(raw[:, k], gap, shortest) for k in range(raw.shape[1])], axis=1)


def debounce(mask: np.ndarray, max_gap: int, min_run: int) -> np.ndarray:
    """Close gaps of at most `max_gap` frames, then drop runs shorter than `min_run` frames."""
    out = mask.copy()
    runs = intervals(mask)
    for (_, end), (start, _) in zip(runs, runs[1:]):
        if start - end - 1 <= max_gap:
            out[end + 1:start] = True
    for start, end in intervals(out):
        if end - start + 1 < min_run:
            out[start:end + 1] = False
    return out


def ball_contacts(points: BodyPoints, ball: np.ndarray, settings: ContactSettings = ContactSettings(),
                  source="") -> np.ndarray:
    """(F, 3) bool: left hand, right hand, ball-floor contact from a ball track."""
    bad = np.isnan(ball).any(axis=-1)
    if bad.any():
        start, end = _first_run(bad)
        raise CourtsideError(f"ball track has no position (NaN) at frames {start}-{end}; solve or edit the "
                             "ball there first", source)
    gap = np.linalg.norm(points.palms - ball[:, None], axis=-1) - settings.ball_radius
    hands = gap < settings.hand_margin
    floor = points.height(ball) < settings.ball_radius + settings.ball_margin
    return np.concatenate([hands, floor[:, None]], axis=1)


FLAG_HAND_REACH_M = 0.1  # a flagged contact belongs to a hand whose palm is this close to the ball surface


def flagged_hands(points: BodyPoints, ball: np.ndarray, flag: np.ndarray, radius: float = BALL_RADIUS_M) -> np.ndarray:
    """(F, 2) bool: a source's one hand-ball contact flag given to the hands whose palms are within
    FLAG_HAND_REACH_M of the ball's surface (the nearer one where neither is)."""
    gap = np.linalg.norm(points.palms - ball[:, None], axis=-1) - radius
    gap = np.where(np.isfinite(gap), gap, np.inf)
    hands = flag[:, None] & (gap < FLAG_HAND_REACH_M)
    lone = flag & ~hands.any(axis=1)
    hands[lone, np.argmin(gap[lone], axis=1)] = True
    return hands


def known_ball_contacts(points: BodyPoints, ball: np.ndarray, settings: ContactSettings, resting=None,
                        source="") -> np.ndarray:
    """`ball_contacts` of a track with unknown (NaN) frames: no contact there; a resting ball
    (`resting`, (F,) bool, from the solver) is in no hand until it is lifted."""
    known = ~np.isnan(ball).any(axis=-1)
    out = ball_contacts(points, np.where(known[:, None], ball, 1e6), settings, source) & known[:, None]
    if resting is not None:
        out[:, :2] &= ~resting[:, None]
    return out


def _first_run(mask: np.ndarray) -> tuple[int, int]:
    start = int(np.argmax(mask))
    rest = mask[start:]
    end = start + (int(np.argmin(rest)) if not rest.all() else len(rest)) - 1
    return start, end


def apply_overrides(contacts: np.ndarray, overrides: list[dict], source="") -> np.ndarray:
    """Force contact on or off over frame ranges: [{"bone": "left_foot", "start": 10, "end": 20, "value": 1}]."""
    out = contacts.copy()
    for i, o in enumerate(overrides or []):
        try:
            bone = CONTACT_BONES.index(o["bone"])
            start, end, value = int(o["start"]), int(o["end"]), bool(o["value"])
        except (KeyError, ValueError, TypeError):
            raise CourtsideError(f"contact override {i} needs bone (one of {', '.join(CONTACT_BONES)}), "
                                 "start, end and value", source) from None
        if not 0 <= start <= end < len(contacts):
            raise CourtsideError(f"contact override {i}: frames {start}-{end} are not inside the clip "
                                 f"(0-{len(contacts) - 1})", source)
        out[start:end + 1, bone] = value
    return out


def intervals(mask: np.ndarray) -> list[list[int]]:
    """Runs of True as inclusive [start, end] frame pairs (compact, readable in a sidecar)."""
    padded = np.concatenate([[False], mask.astype(bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [[int(s), int(e) - 1] for s, e in zip(edges[::2], edges[1::2])]


def from_intervals(runs, frames: int) -> np.ndarray:
    mask = np.zeros(frames, dtype=bool)
    for start, end in runs:
        mask[max(start, 0):min(end, frames - 1) + 1] = True
    return mask
