"""The metric maths of the evaluation harness: small pure functions on arrays (docs/evaluation.md).

Each takes plain arrays (frames first) and returns numbers or per-frame masks, so every one has an
analytic test (tests/test_quality_metrics.py). Foot skating itself is `runtime.metrics.foot_skating`
(the MANN / LMP measure), given each foot's own floor here.
"""
from __future__ import annotations

import math

import numpy as np

from ..contacts import FLOOR_PERCENTILE
from ..runtime.metrics import REACHED, SMOOTH_FRAMES, foot_skating

# Posture checks, calibrated on the 16 CMU clips (docs/evaluation.md gives the mocap's own numbers).
TPOSE_ARM_DEG = 25.0  # both upper arms this close to horizontal ...
TPOSE_SIDEWAYS_DEG = 45.0  # ... and this close to straight out to the side, seen from above ...
TPOSE_MIN_S = 0.25  # ... for at least this long: a T-pose-like posture
CROUCH_FRACTION = 0.6  # hips below this share of the standing hips height: a collapsed crouch
STOOP_TRUNK_DEG = 40.0  # hips-to-neck this far from vertical ...
STOOP_KNEE_DEG = 45.0  # ... with both knees bent this far ...
STOOP_MAX_S = 2.0  # ... held longer than this is a crouch collapse (CMU holds one 1.43 s at most)
REVERSAL_DROP_M = 0.02  # a mid-air low point counts when the ball fell and rose at least this much ...
REVERSAL_WINDOW_S = 0.3  # ... within this either side of it
STEP_MIN_SPEED = 0.3  # m/s: a change of the commanded velocity at least this large is a move step
PLATEAU_MIN_S = 0.5  # the commanded velocity held this long before and after a step
# A start from standing: the root's speed leaves this (m/s) and gets to at least START_MOVING_M_S
# within START_WINDOW_S.
START_STILL_M_S, START_MOVING_M_S, START_WINDOW_S = 0.15, 0.8, 2.0
PLATEAU_TOLERANCE = 1e-3  # m/s per frame: commanded velocity this steady counts as held


# -- feet ------------------------------------------------------------------------------------------

def own_floors(heights: np.ndarray) -> np.ndarray:
    """Each foot's own floor (feet,): the low percentile of its end's height, as the floor of a
    mocap clip is found (`contacts.fit_floor`), so a toe joint that rests above the sole counts as
    on the floor."""
    return np.percentile(heights, FLOOR_PERCENTILE, axis=0)


def skating(feet: np.ndarray, heights: np.ndarray, fps: float) -> float:
    """Foot skating in m/s (the MANN / LMP measure, `runtime.metrics.foot_skating`), each foot
    measured from its own floor. feet (F, 2, 3) world foot ends, heights (F, 2) above the floor."""
    floors = own_floors(heights)
    points = np.concatenate([feet[..., :2], heights[..., None]], axis=-1)
    return float(sum(foot_skating(points[:, k:k + 1], fps, floor=floors[k]) for k in range(points.shape[1])))


def penetration(heights: np.ndarray) -> float:
    """Mean depth of the foot ends below the floor (m), over frames and feet."""
    return float(np.maximum(-heights, 0.0).mean())


def planted_float(heights: np.ndarray, planted: np.ndarray, rest_heights: np.ndarray) -> float:
    """Mean height (m) of planted foot ends above where a planted mocap foot end rests
    (`rest_heights` per foot); 0 where nothing is planted."""
    above = np.maximum(heights - rest_heights, 0.0)
    return float(above[planted].mean()) if planted.any() else 0.0


def planted_heights(heights: np.ndarray, planted: np.ndarray) -> np.ndarray:
    """(feet,) median height of each foot end while planted (NaN for a foot never planted)."""
    return np.array([np.median(heights[planted[:, k], k]) if planted[:, k].any() else np.nan
                     for k in range(heights.shape[1])])


# -- smoothness and the skeleton -------------------------------------------------------------------

def jerk(positions: np.ndarray, fps: float) -> np.ndarray:
    """(F - 3, J) jerk magnitude (m/s^3) of joint tracks (F, J, 3): the third finite difference."""
    return np.linalg.norm(np.diff(positions, n=3, axis=0), axis=-1) * fps ** 3


def bone_length_variation(positions: np.ndarray, parents) -> float:
    """The largest relative change of a bone's length over the motion: max over bones of
    (max - min) / mean of the joint-to-parent distance (bones under 1 mm are skipped)."""
    worst = 0.0
    for j, p in enumerate(parents):
        if p < 0:
            continue
        length = np.linalg.norm(positions[:, j] - positions[:, p], axis=-1)
        mean = float(length.mean())
        if mean > 1e-3:
            worst = max(worst, float(np.ptp(length)) / mean)
    return worst


# -- ball and body ---------------------------------------------------------------------------------

def segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points (..., 3) to the segments a-b (..., 3), broadcast."""
    ab = b - a
    t = np.clip(np.sum((points - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[..., None] * ab), axis=-1)


def inside_capsules(points: np.ndarray, a: np.ndarray, b: np.ndarray, radius) -> np.ndarray:
    """(F,) bool: points (F, 3) inside any of the capsules a-b (F, S, 3) of `radius` (scalar or (S,))."""
    return (segment_distance(points[:, None], a, b) < np.asarray(radius)).any(axis=1)


def hand_gap(ball: np.ndarray, palms: np.ndarray, radius: float) -> np.ndarray:
    """(F,) distance from the nearer palm to the ball's surface (m; 0 = touching, < 0 = inside)."""
    return np.linalg.norm(palms - ball[:, None], axis=-1).min(axis=1) - radius


def events(contact: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(onsets, offsets) frame indices of a bool contact track: where it switches on (a catch) and
    the last frame before it switches off (a push / release)."""
    c = np.asarray(contact, dtype=bool).astype(np.int8)
    d = np.diff(c)
    return np.flatnonzero(d == 1) + 1, np.flatnonzero(d == -1)


def contact_gaps(palms: np.ndarray, ball: np.ndarray, hand_contact: np.ndarray, radius: float) -> np.ndarray:
    """Palm to ball surface (m, clipped at 0) at every catch and push: each frame a hand's contact
    (F, H) switches on, and the last frame before it switches off, where the ball (F, 3) is known;
    palms (F, H, 3). Left hand's events first."""
    out = []
    for k in range(hand_contact.shape[1]):
        on, off = events(hand_contact[:, k])
        frames = np.r_[on, off].astype(int)
        gap = np.linalg.norm(palms[frames, k] - ball[frames], axis=-1) - radius
        out.append(np.maximum(gap[np.isfinite(gap)], 0.0))
    return np.concatenate(out) if out else np.zeros(0)


def turning_points(height: np.ndarray, fps: float, lowest: bool = True) -> np.ndarray:
    """Frames where a height track turns round (lowest: a low point; else a high point), with a
    change of at least REVERSAL_DROP_M within REVERSAL_WINDOW_S on both sides (no jitter)."""
    h = -np.asarray(height, dtype=float) if not lowest else np.asarray(height, dtype=float)
    w = max(int(round(REVERSAL_WINDOW_S * fps)), 1)
    out = []
    for i in range(1, len(h) - 1):
        if h[i] <= h[i - 1] and h[i] < h[i + 1] and h[max(i - w, 0):i].max() - h[i] >= REVERSAL_DROP_M \
                and h[i + 1:i + 1 + w].max() - h[i] >= REVERSAL_DROP_M:
            out.append(i)
    return np.array(out, dtype=int)


def midair_reversals(height: np.ndarray, gap: np.ndarray, fps: float, radius: float, hand_near: float) -> np.ndarray:
    """Frames where the ball stops falling and goes back up in mid-air with no hand within
    `hand_near` of its surface. A low point counts as mid-air when the ball's bottom (centre minus
    `radius`) is higher than it moves in a frame either side: a floor bounce sampled at 30 Hz
    shows its low point above the floor, but moving that fast."""
    low = turning_points(height, fps)
    if len(low) == 0:
        return low
    step = np.maximum(height[low - 1] - height[low], height[np.minimum(low + 1, len(height) - 1)] - height[low])
    return low[(height[low] - radius > step) & (gap[low] > hand_near)]


# -- posture checks --------------------------------------------------------------------------------

def runs_longer_than(mask: np.ndarray, frames: int) -> np.ndarray:
    """The frames of `mask` that lie in runs longer than `frames`."""
    out = np.zeros(len(mask), dtype=bool)
    start = None
    for i, on in enumerate(list(mask) + [False]):
        if on and start is None:
            start = i
        elif not on and start is not None:
            if i - start > frames:
                out[start:i] = True
            start = None
    return out


def longest_run(mask: np.ndarray) -> int:
    """Frames in the longest run of True."""
    best = run = 0
    for on in mask:
        run = run + 1 if on else 0
        best = max(best, run)
    return best


def arm_elevations(upper_arms: np.ndarray) -> np.ndarray:
    """(F, 2) how far (degrees, unsigned) each upper arm (F, 2, 3) points from horizontal."""
    unit = upper_arms / np.maximum(np.linalg.norm(upper_arms, axis=-1, keepdims=True), 1e-9)
    return np.abs(np.degrees(np.arcsin(np.clip(unit[..., 2], -1.0, 1.0))))


def arm_splays(upper_arms: np.ndarray) -> np.ndarray:
    """(F, 2) the heading (degrees) of the left and right upper arms (F, 2, 3, root frame: x forward,
    y left) seen from above: 0 straight ahead, 90 straight out to its own side, < 0 across the body."""
    outward = upper_arms[..., 1] * np.array([1.0, -1.0])
    return np.degrees(np.arctan2(outward, upper_arms[..., 0]))


def tpose_deviation(upper_arms: np.ndarray) -> np.ndarray:
    """(F,) degrees the farther of the two upper arms (F, 2, 3, root frame) is from its T-pose
    direction, level and straight out to its own side (0: an exact T-pose)."""
    unit = upper_arms / np.maximum(np.linalg.norm(upper_arms, axis=-1, keepdims=True), 1e-9)
    return np.degrees(np.arccos(np.clip(unit[..., 1] * np.array([1.0, -1.0]), -1.0, 1.0))).max(axis=1)


def tpose_frames(upper_arms: np.ndarray, fps: float) -> np.ndarray:
    """(F,) bool: T-pose-like frames, both upper arms (F, 2, 3, root frame, left then right) within
    TPOSE_ARM_DEG of horizontal and within TPOSE_SIDEWAYS_DEG of straight out to the side, for at
    least TPOSE_MIN_S. Arms held level in front (a shot's set point or follow-through) or behind do
    not count."""
    sideways = np.abs(arm_splays(upper_arms) - 90.0) <= TPOSE_SIDEWAYS_DEG
    out = (arm_elevations(upper_arms) < TPOSE_ARM_DEG) & sideways
    return runs_longer_than(out.all(axis=1), int(math.ceil(TPOSE_MIN_S * fps)) - 1)


def bend_angles(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Degrees the chain a-b-c bends at b: 0 straight (a knee's or an elbow's flexion)."""
    u, v = b - a, c - b
    cos = (u * v).sum(-1) / np.maximum(np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1), 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def tilt_from_vertical(lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Degrees the segment lower -> upper leans from straight up (the trunk's pitch or roll)."""
    d = upper - lower
    return np.degrees(np.arccos(np.clip(d[..., 2] / np.maximum(np.linalg.norm(d, axis=-1), 1e-12), -1.0, 1.0)))


def stooped(trunk_tilt: np.ndarray, knee_flexion: np.ndarray) -> np.ndarray:
    """(F,) bool: trunk leaning STOOP_TRUNK_DEG or more with both knees (F, 2) bent STOOP_KNEE_DEG."""
    return (trunk_tilt > STOOP_TRUNK_DEG) & (knee_flexion.min(axis=1) > STOOP_KNEE_DEG)


def crouch_collapse(hips_height: np.ndarray, standing_hips: float, trunk_tilt: np.ndarray,
                    knee_flexion: np.ndarray, fps: float, crouch_asked=None) -> np.ndarray:
    """(F,) bool where no crouch is asked: hips below CROUCH_FRACTION of the standing hips height,
    or a stooped crouch (`stooped`) held longer than STOOP_MAX_S."""
    low = hips_height < CROUCH_FRACTION * standing_hips
    low |= runs_longer_than(stooped(trunk_tilt, knee_flexion), int(math.floor(STOOP_MAX_S * fps)))
    return low if crouch_asked is None else low & ~np.asarray(crouch_asked, dtype=bool)


def shot_form(palms_z: np.ndarray, head_z: np.ndarray, hips_z: np.ndarray, release: int, fps: float,
              window_s: float = 1.5) -> dict:
    """A shot's form in the `window_s` before the release frame: how far both hands got above the
    head (m, the best frame; > 0 = above) and the knee dip: the largest fall of the hips from a
    higher point earlier in the window (m; peak to trough, so a dip that began before some fixed
    instant is measured whole: the ballplay turn-hook layup's starts 1.35 s before its release)."""
    start = max(release - int(round(window_s * fps)), 0)
    span = slice(start, release + 1)
    hands = float((palms_z[span].min(axis=1) - head_z[span]).max())
    hips = np.asarray(hips_z[span], dtype=float)
    dip = float((np.maximum.accumulate(hips) - hips).max())
    return {"hands_above_head_m": hands, "knee_dip_m": dip}


# -- control following -----------------------------------------------------------------------------

def smooth_velocity(positions: np.ndarray, fps: float, frames: int = SMOOTH_FRAMES) -> np.ndarray:
    """(F, 2) floor-plane velocity of a track (F, 2+), central differences and a centred moving
    average of `frames` (the smoothing `runtime.metrics.responsiveness` uses)."""
    v = np.gradient(positions[:, :2], axis=0) * fps
    if frames <= 1 or len(v) < frames:
        return v
    kernel = np.ones(frames) / frames
    pad = np.pad(v, ((frames // 2, frames - 1 - frames // 2), (0, 0)), mode="edge")
    return np.stack([np.convolve(pad[:, k], kernel, mode="valid") for k in range(2)], axis=-1)


def wrap_angle(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def rmse(error: np.ndarray) -> float:
    """Root mean square of an error (F,) or of error vectors' lengths (F, D)."""
    e = np.asarray(error, dtype=float)
    squared = e ** 2 if e.ndim == 1 else np.sum(e ** 2, axis=-1)
    return float(np.sqrt(squared.mean())) if e.size else 0.0


def plateaus(velocity: np.ndarray, fps: float) -> list[tuple[int, int]]:
    """[start, end) frame runs where a commanded velocity (F, 2) is held for PLATEAU_MIN_S."""
    steady = np.r_[True, np.linalg.norm(np.diff(velocity, axis=0), axis=-1) < PLATEAU_TOLERANCE]
    runs, start = [], None
    for i, on in enumerate(list(steady) + [False]):
        if on and start is None:
            start = i
        elif not on and start is not None:
            if i - start >= PLATEAU_MIN_S * fps:
                runs.append((start, i))
            start = None
    return runs


def first_reach(progress: np.ndarray, reached: float = REACHED):
    """Index of the first value >= reached, or None."""
    hits = np.flatnonzero(progress >= reached)
    return None if len(hits) == 0 else int(hits[0])


def step_responses(commanded: np.ndarray, realised: np.ndarray, fps: float) -> list[dict]:
    """The move steps of a commanded velocity (F, 2): between two held plateaus that differ by at
    least STEP_MIN_SPEED. For each, `t90` is how much later than the command the realised velocity
    (F, 2) gets 90 % of the way from the old to the new command (s; None: never in the new plateau).
    Progress is the projection on the change, so a ramped command is measured from its own 90 %."""
    out = []
    runs = plateaus(commanded, fps)
    for (s0, e0), (s1, e1) in zip(runs, runs[1:]):
        old, new = commanded[e0 - 1], commanded[s1]
        change = new - old
        size = float(np.linalg.norm(change))
        if size < STEP_MIN_SPEED:
            continue
        span = slice(e0 - 1, e1)

        def progress(v):
            return (v[span] - old) @ change / size ** 2

        cmd, real = first_reach(progress(commanded)), first_reach(progress(realised))
        out.append({"frame": e0 - 1, "from": old.tolist(), "to": new.tolist(),
                    "t90": None if real is None else max(real - cmd, 0) / fps,
                    "window_s": (e1 - e0 + 1) / fps})
    return out


def start_rises(speed: np.ndarray, fps: float, still: float = START_STILL_M_S, moving: float = START_MOVING_M_S,
                window_s: float = START_WINDOW_S) -> list[float]:
    """Seconds each start from standing takes from 10 % to 90 % of the speed it reaches: a speed
    track (F,) leaving `still` whose highest within `window_s` after is at least `moving`. Needs no
    command, so mocap has one too (what the move step's time to 90 % can be held against)."""
    speed = np.asarray(speed, dtype=float)
    window = max(int(round(window_s * fps)), 1)
    out = []
    for i in np.flatnonzero((speed[:-1] < still) & (speed[1:] >= still)):
        ahead = speed[i:i + window + 1]
        peak = float(ahead.max())
        if peak < moving:
            continue
        t10, t90 = (int(np.argmax(ahead >= share * peak)) for share in (0.1, 0.9))
        out.append((t90 - t10) / fps)
    return out


# -- across seeds and against the training poses ---------------------------------------------------

def seed_diversity(tracks: list) -> float:
    """Mean distance (m) between the same joint at the same frame of two runs, over all pairs of
    runs (each (F, J, 3); cut to the shortest)."""
    if len(tracks) < 2:
        return 0.0
    frames = min(len(t) for t in tracks)
    total, pairs = 0.0, 0
    for i in range(len(tracks)):
        for k in range(i + 1, len(tracks)):
            total += float(np.linalg.norm(tracks[i][:frames] - tracks[k][:frames], axis=-1).mean())
            pairs += 1
    return total / pairs


def nearest_distances(query: np.ndarray, reference: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """(N,) Euclidean distance of each row of query (N, D) to its nearest row of reference (M, D)."""
    ref_sq = np.sum(reference ** 2, axis=1)
    out = np.empty(len(query))
    for start in range(0, len(query), chunk):
        q = query[start:start + chunk]
        d2 = np.sum(q ** 2, axis=1)[:, None] - 2.0 * q @ reference.T + ref_sq[None]
        out[start:start + chunk] = np.sqrt(np.maximum(d2.min(axis=1), 0.0))
    return out


# -- comparing two models ----------------------------------------------------------------------------

def paired_difference(a: np.ndarray, b: np.ndarray, resamples: int = 10000, level: float = 0.95,
                      seed: int = 0) -> dict:
    """Two models' values over the same runs (a[i] and b[i] are one preset x style x seed each):
    the mean of b - a, its percentile bootstrap interval at `level` (runs resampled with
    replacement, `resamples` times, a fixed seed so a report is reproducible), and in how many runs
    b is lower / higher. Pairs where either value is not finite are left out. Whether a difference
    is more than the run-to-run spread: the interval leaves out 0."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    keep = np.isfinite(a) & np.isfinite(b)
    d = b[keep] - a[keep]
    if not len(d):
        return {"mean": float("nan"), "low": float("nan"), "high": float("nan"), "runs": 0, "lower": 0, "higher": 0}
    picks = np.random.default_rng(seed).integers(0, len(d), size=(resamples, len(d)))
    means = d[picks].mean(axis=1)
    tail = 50.0 * (1.0 - level)
    low, high = np.percentile(means, [tail, 100.0 - tail])
    return {"mean": float(d.mean()), "low": float(low), "high": float(high), "runs": int(len(d)),
            "lower": int((d < 0).sum()), "higher": int((d > 0).sum())}
