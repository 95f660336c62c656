"""Ball track sources: a ball joint in the mocap, a CSV / JSON track file, a Blender object, or none.

A track is (F, 3) ball-centre positions in metres and Blender axes, sampled at the clip's frames,
NaN where the ball is unknown. (Reconstruction for mocap without a ball is its own module.)
"""
from __future__ import annotations

import csv
import json
import os
from dataclasses import replace

import numpy as np

from .clip import Clip
from .errors import CourtsideError

BALL_RADIUS_M = 0.12
TRACK_EXTENSIONS = (".csv", ".json")


def split_ball_joint(clip: Clip, joint: str) -> Clip:
    """Take a ball joint (and anything under it) out of the skeleton and make it the ball track."""
    sk = clip.skeleton
    if joint not in sk.names:
        raise CourtsideError(f"no joint named '{joint}' for the ball", clip.source)
    j = sk.index(joint)
    drop = {j}
    for k in range(j + 1, len(sk)):
        if sk.parents[k] in drop:
            drop.add(k)
    keep = [k for k in range(len(sk)) if k not in drop]
    if not keep:
        raise CourtsideError("the skeleton has no joints besides the ball", clip.source)
    ball = clip.world_positions()[:, j]
    roles = {k: v for k, v in clip.roles.items() if k != "ball"}
    roles = {k: ([n for n in v if n not in {sk.names[d] for d in drop}] if isinstance(v, list) else v)
             for k, v in roles.items()}
    return replace(clip, skeleton=sk.subset(keep), rotations=clip.rotations[:, keep],
                   translations=clip.translations[:, keep], ball=ball, ball_source=f"joint:{joint}", roles=roles,
                   mirror_pairs=[p for p in clip.mirror_pairs if joint not in p])


def read_track_file(path) -> tuple[np.ndarray, np.ndarray, bool]:
    """(sample times (N,), positions (N, 3), times_are_frames) from a CSV or JSON ball track.

    Times count from the first frame of the mocap file (its T-pose frame included), so a track
    exported by the capture system lines up with the file it belongs to.
    CSV: a header naming `time` (seconds) or `frame` (the mocap's frame index), and `x`, `y`, `z`.
    JSON: {"fps": 30, "start_frame": 0, "positions": [[x, y, z] or null, ...]}.
    Metres, Blender axes (Z up). Empty cells / null mean "ball unknown" for that sample.
    """
    ext = os.path.splitext(os.fspath(path))[1].lower()
    try:
        with open(path, newline="", encoding="utf-8") as f:
            return _read_csv(f, path) if ext == ".csv" else _read_json(f, path)
    except OSError as exc:
        raise CourtsideError(f"cannot read ball track ({exc.strerror or exc})", path) from None
    except UnicodeDecodeError:
        raise CourtsideError("ball track is not a UTF-8 text file", path) from None


def _read_csv(f, path):
    reader = csv.reader(f)
    header = [h.strip().lower() for h in next(reader, [])]
    if not ({"x", "y", "z"} <= set(header) and ("time" in header or "frame" in header)):
        raise CourtsideError("CSV ball track needs a header with time (or frame), x, y, z", path, 1)
    key = "time" if "time" in header else "frame"
    cols = [header.index(c) for c in (key, "x", "y", "z")]
    times, positions = [], []
    for lineno, row in enumerate(reader, start=2):
        if not row or not "".join(row).strip():
            continue
        try:
            cells = [row[c].strip() for c in cols]
        except IndexError:
            raise CourtsideError(f"expected {len(header)} columns, found {len(row)}", path, lineno) from None
        try:
            times.append(float(cells[0]))
            positions.append([float(c) if c else np.nan for c in cells[1:]])
        except ValueError:
            raise CourtsideError("ball track value is not a number", path, lineno) from None
    return np.array(times), np.array(positions).reshape(-1, 3), key == "frame"


def _read_json(f, path):
    try:
        data = json.load(f)
    except json.JSONDecodeError as exc:
        raise CourtsideError(f"invalid JSON ({exc.msg})", path, exc.lineno) from None
    if not isinstance(data, dict) or not isinstance(data.get("positions"), list):
        raise CourtsideError('JSON ball track needs {"fps": ..., "positions": [[x, y, z], ...]}', path)
    fps = data.get("fps")
    if not isinstance(fps, (int, float)) or not fps > 0:
        raise CourtsideError("JSON ball track needs a positive 'fps'", path)
    start = data.get("start_frame", 0)
    rows = []
    for i, p in enumerate(data["positions"]):
        if p is None:
            rows.append([np.nan] * 3)
        elif isinstance(p, list) and len(p) == 3 and all(isinstance(v, (int, float)) for v in p):
            rows.append([float(v) for v in p])
        else:
            raise CourtsideError(f"positions[{i}] is not [x, y, z] or null", path)
    return (start + np.arange(len(rows))) / fps, np.array(rows).reshape(-1, 3), False


def sample_track(times, positions, fps: float, frames: int, times_are_frames=False, path="") -> np.ndarray:
    """Positions at the clip's frame times (linear), NaN outside the track or across unknown samples."""
    if len(times) == 0:
        raise CourtsideError("ball track has no samples", path)
    if times_are_frames:
        times = np.asarray(times) / fps
    if np.any(np.diff(times) <= 0):
        raise CourtsideError("ball track times must increase", path)
    t = np.arange(frames) / fps
    out = np.full((frames, 3), np.nan)
    inside = (t >= times[0] - 1e-9) & (t <= times[-1] + 1e-9)
    for axis in range(3):
        out[inside, axis] = np.interp(t[inside], times, positions[:, axis])  # NaN spreads to neighbours
    return out


def attach_track_file(clip: Clip, path) -> Clip:
    times, positions, in_frames = read_track_file(path)
    ball = sample_track(times, positions, clip.fps, clip.frames, in_frames, path)
    return replace(clip, ball=ball, ball_source=f"file:{os.fspath(path)}")
