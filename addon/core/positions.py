"""Joint-position mocap (optical joint centres, markerless or keypoint capture) -> Clip.

A file gives a skeleton (joint names, parents) and each joint's world position per frame; the
formats (npz, CSV, JSON) are in docs/positions.md. The Clip gets constant bone lengths and local
rotations derived so that forward kinematics gives the positions back:

- rest offsets: each bone's median length over the clip, along its direction in the frame where
  the body stands tallest, turned about the up axis so the body's left points to +X (as CMU's rest);
- a joint with one child (or children in one line) turns by the smallest rotation, in its parent's
  frame, that aims its rest bone at the observed child: no twist of its own, the parent's twist;
- a joint whose children span a plane (hips, chest, a wrist with finger bases) takes the rotation
  that best maps its rest child offsets onto the observed ones (least squares, SVD): the plane of
  the children sets the twist, exactly when the body is rigid;
- each bone is aimed from the joint's forward-kinematics position, so the only error left is a
  measured length that differs from the median; `position_error` reports it per joint.
Units and the up axis (Y or Z) are detected as for BVH; the result is metres, Z up.
"""
from __future__ import annotations

import csv
import io
import json
import os
import re
import zipfile
from dataclasses import dataclass

import numpy as np

from . import quat
from .clip import Clip, check_unit_scale, snap_fps, y_up_to_z_up
from .errors import CourtsideError
from .roles import classify, detect_roles, mirror_pairs
from .sidecar_schema import FPS_RANGE
from .skeleton import Skeleton
from .units import detect_unit_scale, leg_chains, standing_height

POSITION_EXTENSIONS = (".npz", ".csv", ".json")
NPZ_KEYS = ("positions", "names", "parents", "fps")
MIN_BONE_M = 1e-6  # a joint on top of its parent (3ds Max `lhand` under the wrist) gives no direction
PLANE_MIN = 0.1  # second / first singular value of the child offsets: below it they are one direction
STRETCH_MAX = 0.5  # a bone farther than this share of its median length (and STRETCH_FLOOR_M) ...
STRETCH_FLOOR_M = 0.05  # (centimetres are markerless jitter, whatever the bone)
STRETCH_SHARE = 0.05  # ... in more than this share of the frames is a labelling or tracking error
SNIFF_BYTES = 1 << 16
_ZIP_MAGIC, _NPY_MAGIC = b"PK\x03\x04", b"\x93NUMPY"
_AXES = "xyz"
_JOINT_COLUMN = re.compile(r"(.+)\.([xyzXYZ])")  # CSV header cells: <joint>.x


@dataclass
class JointPositions:
    """What a positions file holds, validated: float64 arrays, parents before children."""
    path: str
    names: tuple[str, ...]
    parents: np.ndarray  # (J,) int, -1 for a root
    positions: np.ndarray  # (F, J, 3), finite
    fps: float
    ball: np.ndarray | None = None  # (F, 3), NaN where unknown
    contact: np.ndarray | None = None  # (F,) the source's hand-ball contact flag (npz only)


# -- reading --------------------------------------------------------------------------------------

def read_positions(path) -> JointPositions:
    """Read and validate an npz / CSV / JSON positions file (errors name the file and the problem)."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in POSITION_EXTENSIONS:
        raise CourtsideError(f"not a positions file (expected one of {', '.join(POSITION_EXTENSIONS)})", path)
    try:
        if ext == ".npz":
            data = _read_npz(path)
        else:
            with open(path, newline="", encoding="utf-8") as f:
                data = _read_csv(f, path) if ext == ".csv" else _read_json(f, path)
    except OSError as exc:
        raise CourtsideError(f"cannot read ({exc.strerror or exc})", path) from None
    except UnicodeDecodeError:
        raise CourtsideError("is not a UTF-8 text file", path) from None
    return _validated(data)


def holds_joint_positions(path) -> bool:
    """Cheap look at the content, for folder listings: joints here, not a ball track or a model."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    try:
        with open(path, "rb") as f:
            head = f.read(SNIFF_BYTES)
            if ext == ".npz":
                if not head.startswith(_ZIP_MAGIC):
                    return False
                with np.load(path, allow_pickle=False) as archive:
                    return set(NPZ_KEYS[:3]) <= set(archive.files)
            if ext == ".json":
                text = head + f.read()
                return b'"joints"' in text and b'"frames"' in text
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        return False
    if ext == ".csv":
        rows = [r for r in csv.reader(io.StringIO(head.decode("utf-8", "replace"))) if r and not r[0].startswith("#")]
        return bool(rows) and any(_JOINT_COLUMN.fullmatch(c.strip()) for c in rows[0])
    return False


def _read_npz(path) -> JointPositions:
    with open(path, "rb") as f:
        magic = f.read(len(_ZIP_MAGIC))
    if magic.startswith(_NPY_MAGIC[:4]):
        raise CourtsideError("is a single .npy array renamed .npz; a positions npz is an archive of named "
                             f"arrays ({', '.join(NPZ_KEYS)}), written with numpy.savez", path)
    if magic != _ZIP_MAGIC:
        raise CourtsideError("is not an npz archive (numpy.savez writes one)", path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            missing = [k for k in NPZ_KEYS if k not in archive.files]
            if missing:
                raise CourtsideError(f"has no {', '.join(missing)} array (a positions npz holds "
                                     f"{', '.join(NPZ_KEYS)}; ball and contact are optional)", path)
            arrays = {k: archive[k] for k in NPZ_KEYS + ("ball", "contact") if k in archive.files}
    except ValueError as exc:  # object arrays need pickle, which is never loaded
        raise CourtsideError(f"holds pickled (object) arrays, which Courtside does not load: save plain numeric "
                             f"and string arrays ({exc})", path) from None
    except (OSError, EOFError, zipfile.BadZipFile) as exc:
        raise CourtsideError(f"damaged npz archive ({exc})", path) from None
    names = arrays["names"]
    if names.ndim != 1 or names.dtype.kind not in "US":
        raise CourtsideError(f"names must be a 1-D array of strings, got {names.dtype} of shape {names.shape}", path)
    parents = arrays["parents"]
    if parents.ndim != 1 or parents.dtype.kind not in "iu":
        raise CourtsideError(f"parents must be a 1-D array of integers, got {parents.dtype} of shape "
                             f"{parents.shape}", path)
    fps = arrays["fps"]
    if fps.shape not in ((), (1,)) or fps.dtype.kind not in "iuf":
        raise CourtsideError(f"fps must be one number, got {fps.dtype} of shape {fps.shape}", path)
    return JointPositions(path=path, names=tuple(str(n.decode() if isinstance(n, bytes) else n) for n in names),
                          parents=parents.astype(np.int64), positions=_numeric(arrays["positions"], "positions", path),
                          fps=float(fps.reshape(())), ball=_numeric(arrays.get("ball"), "ball", path),
                          contact=_numeric(arrays.get("contact"), "contact", path))


def _numeric(values, what, path):
    if values is None:
        return None
    if values.dtype.kind not in "iufb":
        raise CourtsideError(f"{what} must be numbers, got {values.dtype}", path)
    return values.astype(np.float64)


def _read_csv(f, path) -> JointPositions:
    """`# fps: 60` comment lines, a header `frame` (or `time`) then `<joint>.x,<joint>.y,<joint>.z`...,
    a `parent` row naming each joint's parent in its `.x` column (empty for a root), one row per frame."""
    lines = f.read().splitlines()
    comments = {}
    body_start = 0
    while body_start < len(lines) and lines[body_start].lstrip().startswith("#"):
        key, _, value = lines[body_start].lstrip("# \t").partition(":")
        comments[key.strip().lower()] = (value.strip(), body_start + 1)
        body_start += 1
    rows = list(csv.reader(lines[body_start:]))
    header = [h.strip() for h in (rows[0] if rows else [])]
    lower = [h.lower() for h in header]
    if {"x", "y", "z"} <= set(lower):
        raise CourtsideError("is a ball track (columns x, y, z), not joint positions: give it to a clip as its "
                             'ball in the sidecar ("ball": {"source": "file", "file": ...})', path, body_start + 1)
    if not header or lower[0] not in ("frame", "time"):
        raise CourtsideError("the header must start with frame (or time), then <joint>.x, <joint>.y, <joint>.z "
                             "columns", path, body_start + 1)
    joints, columns = [], {}
    for k, cell in enumerate(header[1:], start=1):
        m = _JOINT_COLUMN.fullmatch(cell)
        if not m:
            raise CourtsideError(f"column '{cell}' is not <joint>.x, .y or .z", path, body_start + 1)
        key = (m.group(1), m.group(2).lower())
        if key in columns:
            raise CourtsideError(f"column '{cell}' appears twice", path, body_start + 1)
        if m.group(1) not in joints:
            joints.append(m.group(1))
        columns[key] = k
    for joint in joints:
        lacking = [a for a in _AXES if (joint, a) not in columns]
        if lacking:
            raise CourtsideError(f"joint '{joint}' has no {', '.join('.' + a for a in lacking)} column",
                                 path, body_start + 1)
    if len(rows) < 2 or not rows[1] or rows[1][0].strip().lower() != "parent":
        raise CourtsideError("the second row must be the parent row: 'parent', then each joint's parent name in "
                             "its .x column (empty for the root)", path, body_start + 2)
    ball = [j for j in joints if classify(j)[1] == "ball"]
    body = [j for j in joints if j not in ball]
    parent_row = rows[1] + [""] * (len(header) - len(rows[1]))
    parent_names = {j: parent_row[columns[(j, "x")]].strip() or None for j in body}
    order, parents = _order_joints(body, parent_names, path)
    index = np.array([[columns[(j, a)] for a in _AXES] for j in order], dtype=np.int64).reshape(-1, 3)
    times, values = [], []
    for lineno, row in enumerate(rows[2:], start=body_start + 3):
        if not row or not "".join(row).strip():
            continue
        if len(row) != len(header):
            raise CourtsideError(f"expected {len(header)} columns, found {len(row)}", path, lineno)
        try:
            times.append(float(row[0]))
            values.append([float(c) if c.strip() else np.nan for c in row])
        except ValueError:
            raise CourtsideError("a value is not a number", path, lineno) from None
    table = np.array(values, dtype=np.float64).reshape(-1, len(header))
    fps = _csv_fps(np.array(times), lower[0], comments, path)
    ball_track = table[:, [columns[(ball[0], a)] for a in _AXES]] if ball else None
    return JointPositions(path=path, names=tuple(order), parents=parents, positions=table[:, index], fps=fps,
                          ball=ball_track)


def _csv_fps(times, key, comments, path) -> float:
    if len(times) == 0:
        raise CourtsideError("has no frames", path)
    if key == "time":
        steps = np.diff(times)
        if len(steps) == 0 or np.any(steps <= 0):
            raise CourtsideError("needs at least two times, increasing", path)
        step = float(np.median(steps))
        if np.any(np.abs(steps - step) > 0.01 * step):
            raise CourtsideError("times are not evenly spaced (one frame rate per file)", path)
        return 1.0 / step
    if np.any(np.diff(times) != 1):
        raise CourtsideError("frame numbers must count up by one from row to row", path)
    if "fps" not in comments:
        raise CourtsideError("needs a '# fps: <rate>' line above the header (or a time column)", path, 1)
    value, line = comments["fps"]
    try:
        return float(value)
    except ValueError:
        raise CourtsideError(f"fps '{value}' is not a number", path, line) from None


def _read_json(f, path) -> JointPositions:
    """{"fps": 60, "joints": [{"name": ..., "parent": name or null}, ...], "frames": [[[x, y, z], ...], ...],
    "ball": [[x, y, z] or null, ...] (optional)}."""
    try:
        data = json.load(f)
    except json.JSONDecodeError as exc:
        raise CourtsideError(f"invalid JSON ({exc.msg})", path, exc.lineno) from None
    if isinstance(data, dict) and "positions" in data and "joints" not in data:
        raise CourtsideError('is a ball track ({"fps", "positions"}), not joint positions: give it to a clip as '
                             'its ball in the sidecar ("ball": {"source": "file", "file": ...})', path)
    if not isinstance(data, dict) or not isinstance(data.get("joints"), list) or not isinstance(data.get("frames"), list):
        raise CourtsideError('JSON positions need {"fps": ..., "joints": [{"name": ..., "parent": ...}, ...], '
                             '"frames": [[[x, y, z], ...], ...]}', path)
    fps = data.get("fps")
    if not isinstance(fps, (int, float)) or isinstance(fps, bool):
        raise CourtsideError(f"fps must be a number, got {fps!r}", path)
    names, parent_names = [], {}
    for k, joint in enumerate(data["joints"]):
        if not (isinstance(joint, dict) and isinstance(joint.get("name"), str)
                and (joint.get("parent") is None or isinstance(joint.get("parent"), str))):
            raise CourtsideError(f'joints[{k}] must be {{"name": "...", "parent": "..." or null}}', path)
        names.append(joint["name"])
        parent_names[joint["name"]] = joint.get("parent")
    order, parents = _order_joints(names, parent_names, path)
    frames = _json_array(data["frames"], (len(names), 3), "frames", path)
    ball = None if data.get("ball") is None else _json_array(data["ball"], (3,), "ball", path)
    index = [names.index(n) for n in order]
    return JointPositions(path=path, names=tuple(order), parents=parents, positions=frames[:, index],
                          fps=float(fps), ball=ball)


def _json_array(value, shape, what, path) -> np.ndarray:
    """A float array (N, *shape) from nested lists, null as NaN; the first bad entry is named."""
    if not isinstance(value, list):
        raise CourtsideError(f"{what} must be a list", path)
    if what == "ball":  # a whole sample may be null: the ball unknown there
        value = [[None] * 3 if p is None else p for p in value]
    try:
        array = np.array(value, dtype=np.float64)
        if array.shape[1:] == shape or array.size == 0:
            return array.reshape(-1, *shape)
    except (ValueError, TypeError):
        pass
    for i, entry in enumerate(value):
        points = entry if len(shape) == 2 else [entry]
        if len(shape) == 2 and not (isinstance(entry, list) and len(entry) == shape[0]):
            size = len(entry) if isinstance(entry, list) else type(entry).__name__
            raise CourtsideError(f"{what}[{i}] has {size} joints, the file names {shape[0]} joints", path)
        for j, p in enumerate(points):
            if not (isinstance(p, list) and len(p) == 3 and all(v is None or isinstance(v, (int, float)) for v in p)):
                where = f"{what}[{i}][{j}]" if len(shape) == 2 else f"{what}[{i}]"
                raise CourtsideError(f"{where} is not [x, y, z]", path)
    raise CourtsideError(f"{what} is not a list of [x, y, z]", path)


def _order_joints(names, parent_names: dict, path) -> tuple[list[str], np.ndarray]:
    """Joints reordered so parents come before children (stable), and parent indices; unknown parent
    names and cycles are errors."""
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise CourtsideError(f"joint names appear twice: {', '.join(twice)}", path)
    unknown = [f"'{p}' (parent of {n})" for n, p in parent_names.items() if p is not None and p not in parent_names]
    if unknown:
        raise CourtsideError(f"unknown joint names: {', '.join(unknown)}", path)
    order, placed = [], set()
    while len(order) < len(names):
        before = len(order)
        for n in names:  # in file order: a file already ordered keeps its order
            if n not in placed and (parent_names[n] is None or parent_names[n] in placed):
                order.append(n)
                placed.add(n)
        if len(order) == before:
            rest = [n for n in names if n not in placed]
            raise CourtsideError(f"the parents form a cycle: {', '.join(rest)}", path)
    index = {n: i for i, n in enumerate(order)}
    return order, np.array([index[parent_names[n]] if parent_names[n] is not None else -1 for n in order],
                           dtype=np.int64)


def _validated(data: JointPositions) -> JointPositions:
    path, names, parents, pos = data.path, data.names, data.parents, data.positions
    if pos.ndim != 3 or pos.shape[2] != 3:
        raise CourtsideError(f"positions must be (frames, joints, 3), got shape {pos.shape}", path)
    frames, joints = pos.shape[:2]
    if frames == 0 or joints == 0:
        raise CourtsideError(f"positions are empty ({frames} frames, {joints} joints)", path)
    if not len(names) == len(parents) == joints:
        raise CourtsideError(f"lengths differ: {joints} joints in positions, {len(names)} names, "
                             f"{len(parents)} parents", path)
    if any(not n.strip() for n in names) or len(set(names)) != len(names):
        raise CourtsideError("joint names must be non-empty and unique", path)
    for name, series in (("ball", data.ball), ("contact", data.contact)):
        if series is not None and (len(series) != frames or series.shape[1:] != ((3,) if name == "ball" else ())):
            raise CourtsideError(f"{name} has shape {series.shape}, the positions have {frames} frames", path)
    if data.ball is not None and np.isinf(data.ball).any():
        raise CourtsideError("ball has infinite values (NaN marks an unknown ball)", path)
    if np.any(parents < -1) or np.any(parents >= joints):
        bad = int(np.flatnonzero((parents < -1) | (parents >= joints))[0])
        raise CourtsideError(f"joint '{names[bad]}' has parent index {parents[bad]}, outside 0..{joints - 1}", path)
    _check_order(names, parents, path)
    if not np.isfinite(data.fps) or not FPS_RANGE[0] <= data.fps <= FPS_RANGE[1]:
        raise CourtsideError(f"fps must be a finite number in [{FPS_RANGE[0]:g}, {FPS_RANGE[1]:g}], got {data.fps!r}",
                             path)
    bad = ~np.isfinite(pos).all(axis=-1)
    if bad.any():
        rows = np.flatnonzero(bad.any(axis=1))
        which = [names[j] for j in np.flatnonzero(bad.any(axis=0))]
        raise CourtsideError(f"positions are missing (NaN or infinite) at frames {_frame_list(rows)} "
                             f"(joints {', '.join(which[:6])}{' ...' if len(which) > 6 else ''})", path)
    return data


def _check_order(names, parents, path):
    for j, p in enumerate(parents):
        if p < j:
            continue
        seen, k = set(), j
        while k >= 0 and k not in seen:  # a cycle, or only an order problem?
            seen.add(k)
            k = int(parents[k])
        if k >= 0:
            raise CourtsideError(f"the parents form a cycle through joint '{names[j]}'", path)
        raise CourtsideError(f"joint '{names[j]}' comes before its parent '{names[p]}' (parents must come first)",
                             path)


def _frame_list(frames, most: int = 8) -> str:
    """'3-7, 12, 40-41' for sorted frame indices (the first few ranges)."""
    runs, start = [], frames[0]
    for a, b in zip(frames, list(frames[1:]) + [None]):
        if b != a + 1:
            runs.append(f"{start}" if start == a else f"{start}-{a}")
            start = b
    return ", ".join(runs[:most]) + (" ..." if len(runs) > most else "")


# -- positions -> clip ----------------------------------------------------------------------------

def clip_from_positions(data: JointPositions, unit_scale: float | None = None, name: str | None = None) -> Clip:
    """A Clip (metres, Z up) whose forward kinematics gives `data.positions` back (see the module text)."""
    path, names, parents = data.path, data.names, data.parents
    roles = detect_roles(Skeleton(names, parents, np.zeros((len(names), 3))))
    positions, ball = data.positions, data.ball
    if _up_axis(positions, names, roles, path) == 1:
        positions = y_up_to_z_up(positions)
        ball = None if ball is None else y_up_to_z_up(ball)
    lengths = _bone_lengths(positions, names, parents, path)
    rest = positions[_tallest_frame(positions, names, roles)]
    skeleton = Skeleton(names, parents, _rest_offsets(rest, parents, lengths, names, roles))
    if unit_scale is None:
        height = standing_height(skeleton, 2, legs=leg_chains(roles))
        unit_scale, unit_name = detect_unit_scale(height)
        if unit_name == "auto":
            check_unit_scale(unit_scale, f"the skeleton is {height:g} units tall; the unit scale that makes it "
                                         "1.75 m", path)
    else:
        unit_scale, unit_name = check_unit_scale(unit_scale, path=path), "user"
    skeleton = skeleton.scaled(unit_scale)
    rotations, translations = solve_rotations(parents, skeleton.offsets, positions * unit_scale)
    stem = os.path.splitext(os.path.basename(path))[0]
    return Clip(name=name or stem, skeleton=skeleton, rotations=rotations, translations=translations,
                fps=snap_fps(data.fps), source=path, unit_scale=float(unit_scale), unit_name=unit_name,
                ball=None if ball is None else ball * unit_scale, ball_source="none" if ball is None else f"file:{path}")


def position_error(clip: Clip, positions: np.ndarray) -> np.ndarray:
    """(J,) largest distance over the frames between the clip's FK and `positions` (metres, Z up)."""
    return np.linalg.norm(clip.world_positions() - positions, axis=-1).max(axis=0)


def _up_axis(positions, names, roles, path) -> int:
    """1 (Y) or 2 (Z): the axis from the feet to the head (else of the largest extent), pointing up."""
    joints = [roles.get(k) for k in ("head", "left_foot", "right_foot")]
    if all(joints):
        head, left, right = (positions[:, names.index(j)] for j in joints)
        up = np.median(head - 0.5 * (left + right), axis=0)
    else:
        up = np.median(positions.max(axis=1) - positions.min(axis=1), axis=0)
    axis = int(np.argmax(np.abs(up)))
    if axis == 0:
        raise CourtsideError("the skeleton stands along the X axis; only Y-up and Z-up files are supported", path)
    if up[axis] < 0:
        raise CourtsideError(f"the head is below the feet along {_AXES[axis].upper()}: the file is upside down", path)
    return axis


def _bone_lengths(positions, names, parents, path) -> np.ndarray:
    """(J,) median length of each bone (0 for roots); a bone that strays far from it is an error."""
    lengths = np.zeros(len(names))
    child = np.flatnonzero(parents >= 0)
    measured = np.linalg.norm(positions[:, child] - positions[:, parents[child]], axis=-1)
    lengths[child] = np.median(measured, axis=0)
    stray = np.abs(measured - lengths[child]) > np.maximum(STRETCH_MAX * lengths[child], STRETCH_FLOOR_M)
    worst = np.argmax(stray.mean(axis=0)) if len(child) else 0
    if len(child) and stray[:, worst].mean() > STRETCH_SHARE:
        j = child[worst]
        raise CourtsideError(f"bone {names[parents[j]]} -> {names[j]} changes length from "
                             f"{measured[:, worst].min():.3g} to {measured[:, worst].max():.3g} "
                             f"(median {lengths[j]:.3g}): joints mislabelled or the tracking is broken", path)
    return lengths


def _tallest_frame(positions, names, roles) -> int:
    """The rest frame: the head highest above the lower foot (legs and torso straightest), among the
    frames with the head on top (arms down: the standing height is the rest pose's top); else the
    frame whose highest joint is least above the head."""
    joints = [roles.get(k) for k in ("head", "left_foot", "right_foot")]
    if not all(joints):
        return 0
    head, left, right = (positions[:, names.index(j), 2] for j in joints)
    above_head = positions[..., 2].max(axis=1) - head
    if not np.any(above_head <= 0):
        return int(np.argmin(above_head))
    return int(np.argmax(np.where(above_head <= 0, head - np.minimum(left, right), -np.inf)))


def _rest_offsets(rest, parents, lengths, names, roles) -> np.ndarray:
    """(J, 3) offsets: median lengths along the rest frame's bone directions, turned so the body's left
    (the hips' line, else the sum over the left/right pairs) points to +X."""
    offsets = np.zeros_like(rest)
    child = np.flatnonzero(parents >= 0)
    bones = rest[child] - rest[parents[child]]
    norms = np.linalg.norm(bones, axis=-1, keepdims=True)
    keep = lengths[child][:, None] >= MIN_BONE_M
    offsets[child] = np.where(keep, bones / np.maximum(norms, MIN_BONE_M) * lengths[child][:, None], 0.0)
    roots = np.flatnonzero(parents < 0)
    offsets[roots, 2] = rest[roots, 2]  # the rest pose stands above the origin at its own height
    index = {n: i for i, n in enumerate(names)}
    hips = [roles.get(f"{side}_upper_leg") for side in ("left", "right")]
    pairs = [hips] if all(hips) else mirror_pairs(names)
    lateral = sum((rest[index[a]] - rest[index[b]] for a, b in pairs), np.zeros(3))
    if np.hypot(lateral[0], lateral[1]) > MIN_BONE_M:
        turn = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), -np.arctan2(lateral[1], lateral[0]))
        offsets = quat.rotate(turn, offsets)
    return offsets


def solve_rotations(parents, offsets, positions) -> tuple[np.ndarray, np.ndarray]:
    """(local rotations (F, J, 4), translations (F, J, 3)) for a skeleton with `offsets` so that forward
    kinematics comes as close to `positions` (F, J, 3) as its bone lengths allow.

    Joints in order (parents first), each vectorised over the frames: a joint's FK position is known
    from its parent, then its rotation aims its children (see the module text).
    """
    frames, joints = positions.shape[:2]
    g_rot, g_pos = np.empty((frames, joints, 4)), np.empty((frames, joints, 3))
    local = np.empty((frames, joints, 4))
    for j in range(joints):
        p = parents[j]
        parent_rot = quat.identity((frames,)) if p < 0 else g_rot[:, p]
        g_pos[:, j] = positions[:, j] if p < 0 else g_pos[:, p] + quat.rotate(g_rot[:, p], offsets[j])
        aimed = [c for c in np.flatnonzero(parents == j) if np.linalg.norm(offsets[c]) >= MIN_BONE_M]
        rest = offsets[aimed]
        target = positions[:, aimed] - g_pos[:, j, None]
        if not aimed:
            local[:, j] = quat.identity((frames,))
        elif len(aimed) >= 2 and _spans_plane(rest):
            local[:, j] = quat.multiply(quat.conjugate(parent_rot), _best_rotation(rest, target))
        else:  # one direction: the smallest turn in the parent's frame
            seen = quat.rotate(quat.conjugate(parent_rot), target.sum(axis=1))
            local[:, j] = _swing(rest.sum(axis=0), seen)
        g_rot[:, j] = quat.multiply(parent_rot, local[:, j])
    translations = np.broadcast_to(offsets, (frames, joints, 3)).copy()
    roots = np.flatnonzero(np.asarray(parents) < 0)
    translations[:, roots] = positions[:, roots]
    return quat.make_continuous(local, axis=0), translations


def _spans_plane(vectors) -> bool:
    s = np.linalg.svd(vectors, compute_uv=False)
    return s[1] > PLANE_MIN * s[0]


def _best_rotation(rest, target) -> np.ndarray:
    """(F, 4) rotations R minimising sum |R rest_c - target_c|^2 (Kabsch / Wahba, by SVD)."""
    h = np.einsum("ci,fcj->fij", rest, target)
    u, _, vt = np.linalg.svd(h)
    v = np.swapaxes(vt, -1, -2)
    ut = np.swapaxes(u, -1, -2)
    d = np.sign(np.linalg.det(v @ ut))
    v[..., :, 2] *= np.where(d == 0, 1.0, d)[:, None]
    return quat.from_matrix(v @ ut)


def _swing(a, b) -> np.ndarray:
    """(F, 4) smallest rotations taking direction `a` (3,) to directions `b` (F, 3)."""
    a = a / np.linalg.norm(a)
    b = b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), MIN_BONE_M)
    w = 1.0 + b @ a
    q = np.concatenate([w[:, None], np.cross(a, b)], axis=-1)
    opposite = w < 1e-9  # half a turn about any axis across `a`
    if opposite.any():
        across = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        q[opposite] = np.concatenate([[0.0], across / np.linalg.norm(across)])
    return quat.normalize(q)

