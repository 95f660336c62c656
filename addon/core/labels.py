"""Action labels: stand / move / dribble / hold / shoot.

Automatic labels follow the reference heuristics (lmp.md section 7) as soft per-frame values,
several of which may be active at once; animators edit a list of segments (label + inclusive
frame range), which is what the sidecar stores. Once a user edits the segments they win over the
automatic ones, so re-computing contacts never throws away their work.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .ball import BALL_RADIUS_M
from .contacts import from_intervals, intervals
from .errors import CourtsideError

LABELS = ("stand", "move", "dribble", "hold", "shoot")
MOVE_SPEED = 1.0  # m/s root speed that counts as fully moving
DRIBBLE_RADIUS = 1.25  # m, ball within this horizontal distance of the root
DRIBBLE_GAP_S = 1.0  # flight between hand contacts of at most this is still dribbling
SHOOT_HEIGHT = 1.5  # m above the floor
SHOOT_RISE = 0.5  # m/s
SHOOT_WINDOW_S = 1.0
BALL_RADIUS_MARGIN = 0.05  # m: a ball centre this close above radius height touches the floor
BOUNCE_SPEED = 1.0  # m/s vertical: a low ball moving this fast bounces (not resting before a pick-up)
BOUNCE_WINDOW_S = 0.1  # ... within this of its low point


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _box_smooth(x: np.ndarray, width: int) -> np.ndarray:
    if width <= 1:
        return x
    kernel = np.ones(width) / width
    pad = np.pad(x, (width // 2, width - 1 - width // 2), mode="edge")
    return np.convolve(pad, kernel, mode="valid")


def _fill_short_gaps(mask: np.ndarray, max_gap: int) -> np.ndarray:
    """Also True between two True runs at most `max_gap` frames apart."""
    out = mask.copy()
    runs = intervals(mask)
    for (_, end), (start, _) in zip(runs, runs[1:]):
        if start - end - 1 <= max_gap:
            out[end + 1:start] = True
    return out


def auto_labels(root: np.ndarray, ball: np.ndarray | None, hand_contacts: np.ndarray, fps: float,
                floor=0.0) -> np.ndarray:
    """(F, 5) soft label values in [0, 1] in LABELS order.

    root: (F, 3) hips (or root) positions; ball: (F, 3) or None (no ball: no dribble/hold/shoot);
    hand_contacts: (F, 2) bool, left and right hand on the ball; floor: height of the floor under
    the ball, a number or (F,) per frame.
    """
    frames = len(root)
    floor = np.broadcast_to(np.asarray(floor, dtype=float), (frames,))
    speed = np.linalg.norm(np.gradient(root[:, :2], axis=0), axis=-1) * fps
    move = _box_smooth(_smoothstep(np.minimum(speed, MOVE_SPEED) / MOVE_SPEED), int(round(fps)))  # 30 f at 30 Hz
    values = np.zeros((frames, len(LABELS)))
    values[:, 0] = 1 - move
    values[:, 1] = move
    if ball is None:
        return values
    known = ~np.isnan(ball).any(axis=-1)
    one_hand = hand_contacts.sum(axis=1) == 1
    near = np.zeros(frames, dtype=bool)
    near[known] = np.linalg.norm(ball[known, :2] - root[known, :2], axis=-1) <= DRIBBLE_RADIUS
    vz = np.gradient(np.where(known, ball[:, 2], np.nan)) * fps
    low = known & (ball[:, 2] - floor < BALL_RADIUS_M + BALL_RADIUS_MARGIN)
    fast = np.abs(np.nan_to_num(vz)) >= BOUNCE_SPEED
    bounce = low & (np.convolve(fast, np.ones(2 * int(round(BOUNCE_WINDOW_S * fps)) + 1), mode="same") > 0)
    # A one-hand touch is a dribble when the ball bounces within DRIBBLE_GAP_S before or after it;
    # otherwise the hand carries the ball, which the paper counts as a hold.
    gap = int(DRIBBLE_GAP_S * fps)
    touches = one_hand & near
    dribbling = np.zeros(frames, dtype=bool)
    carry = np.zeros(frames, dtype=bool)
    for start, end in intervals(touches):
        bounced = bounce[max(0, start - gap):start].any() or bounce[end + 1:end + 1 + gap].any()
        (dribbling if bounced else carry)[start:end + 1] = True
    dribble = _fill_short_gaps(dribbling, gap) & known
    hold = hand_contacts.all(axis=1) | (carry & ~dribble)
    # Shoot: the frames before the ball leaves the hands high and rising.
    shoot = np.zeros(frames, dtype=bool)
    in_hand = hand_contacts.any(axis=1)
    for _, end in intervals(in_hand):
        after = min(end + 1, frames - 1)
        if known[after] and ball[after, 2] - floor[after] >= SHOOT_HEIGHT and vz[after] >= SHOOT_RISE:
            shoot[max(0, end - int(SHOOT_WINDOW_S * fps)):end + 1] = True
    values[:, 2] = dribble  # labels overlap as in the reference: a gather is hold and shoot at once
    values[:, 3] = hold
    values[:, 4] = shoot
    return values


@dataclass
class Segment:
    label: str
    start: int
    end: int  # inclusive

    def to_json(self) -> dict:
        return {"label": self.label, "start": self.start, "end": self.end}


def segments_from_values(values: np.ndarray, threshold: float = 0.5) -> list[Segment]:
    segs = [Segment(label, s, e) for k, label in enumerate(LABELS) for s, e in intervals(values[:, k] > threshold)]
    return sorted(segs, key=lambda s: (s.start, LABELS.index(s.label)))


def values_from_segments(segments: list[Segment], frames: int) -> np.ndarray:
    values = np.zeros((frames, len(LABELS)))
    for seg in segments:
        values[:, LABELS.index(seg.label)] = np.maximum(values[:, LABELS.index(seg.label)],
                                                        from_intervals([[seg.start, seg.end]], frames))
    return values


def parse_segments(data, frames: int | None = None, source="") -> list[Segment]:
    """Segments from sidecar JSON, validated (a bad entry names its index and what is wrong)."""
    if not isinstance(data, list):
        raise CourtsideError("labels.segments must be a list", source)
    out = []
    for i, item in enumerate(data):
        try:
            seg = Segment(str(item["label"]), int(item["start"]), int(item["end"]))
        except (KeyError, TypeError, ValueError):
            raise CourtsideError(f"label segment {i} needs label, start and end", source) from None
        if seg.label not in LABELS:
            raise CourtsideError(f"label segment {i}: unknown label '{seg.label}' (use {', '.join(LABELS)})", source)
        if seg.start < 0 or seg.end < seg.start or (frames is not None and seg.end >= frames):
            raise CourtsideError(f"label segment {i}: frames {seg.start}-{seg.end} are outside the clip", source)
        out.append(seg)
    return out


# ---- the edits animators make (each returns a new list; the caller stores it) ----

def set_label(segments: list[Segment], label: str, start: int, end: int) -> list[Segment]:
    """Give frames start..end the label: overlapping segments of the same label are absorbed."""
    if label not in LABELS:
        raise CourtsideError(f"unknown label '{label}'")
    keep = [s for s in segments if not (s.label == label and s.start <= end + 1 and s.end >= start - 1)]
    merged = [s for s in segments if s not in keep]
    lo = min([start] + [s.start for s in merged])
    hi = max([end] + [s.end for s in merged])
    return sorted(keep + [Segment(label, lo, hi)], key=lambda s: (s.start, LABELS.index(s.label)))


def clear_label(segments: list[Segment], label: str | None, start: int, end: int) -> list[Segment]:
    """Remove a label (or every label when None) from frames start..end, trimming segments."""
    out = []
    for s in segments:
        if (label is not None and s.label != label) or s.end < start or s.start > end:
            out.append(s)
            continue
        if s.start < start:
            out.append(Segment(s.label, s.start, start - 1))
        if s.end > end:
            out.append(Segment(s.label, end + 1, s.end))
    return sorted(out, key=lambda s: (s.start, LABELS.index(s.label)))


def split_segment(segments: list[Segment], index: int, frame: int) -> list[Segment]:
    s = segments[index]
    if not s.start < frame <= s.end:
        raise CourtsideError(f"frame {frame} is not inside segment {s.label} {s.start}-{s.end}")
    return segments[:index] + [Segment(s.label, s.start, frame - 1), Segment(s.label, frame, s.end)] + segments[index + 1:]


def merge_segments(segments: list[Segment], first: int, second: int) -> list[Segment]:
    """One segment spanning both, with the first one's label."""
    a, b = segments[first], segments[second]
    merged = Segment(a.label, min(a.start, b.start), max(a.end, b.end))
    rest = [s for i, s in enumerate(segments) if i not in (first, second)]
    return sorted(rest + [merged], key=lambda s: (s.start, LABELS.index(s.label)))


def delete_segment(segments: list[Segment], index: int) -> list[Segment]:
    return segments[:index] + segments[index + 1:]


def label_statistics(per_clip: list[tuple[np.ndarray, float]]) -> list[dict]:
    """Rows like the paper's Table 1: total and per-label duration (minutes) and share.

    per_clip: (values (F, 5), fps) per clip; a frame counts for a label when its value > 0.5.
    """
    total = sum(len(v) / fps for v, fps in per_clip)
    rows = [{"label": "total", "minutes": total / 60, "share": 1.0 if total else 0.0}]
    for k, label in enumerate(LABELS):
        seconds = sum(float(np.sum(v[:, k] > 0.5)) / fps for v, fps in per_clip)
        rows.append({"label": label, "minutes": seconds / 60, "share": seconds / total if total else 0.0})
    return rows


def format_statistics(rows: list[dict]) -> str:
    lines = [f"{'Label':<8} {'Duration':>10} {'Ratio':>7}"]
    for r in rows:
        lines.append(f"{r['label'].capitalize():<8} {r['minutes']:>7.2f}min {100 * r['share']:>6.1f}%")
    return "\n".join(lines)
