"""BVH reading (and writing) for real-world files.

Handles any channel order and rotation order, position channels on any joint, End Sites, several
roots, joint names with spaces (3ds Max "Bip01 L Thigh"), CRLF, tabs, runs of spaces and
scientific notation. Every problem raises CourtsideError naming the file, the line and what is
wrong. The MOTION block is converted with one numpy call, so reading is bandwidth-bound.
"""
from __future__ import annotations

import os
import warnings as warnings_module
from dataclasses import dataclass, field

import numpy as np

from .errors import CourtsideError

CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CHANNEL_LOOKUP = {name.lower(): i for i, name in enumerate(CHANNEL_NAMES)}
MAX_LINE_CHARS = 1_000_000  # a MOTION line of 10,000 channels is ~150 k characters
MAX_JOINTS = 4096


@dataclass
class BVHFile:
    """The file as written: file units and axes, angles in degrees."""

    path: str
    names: list[str]
    parents: list[int]
    offsets: np.ndarray  # (J, 3)
    tails: np.ndarray  # (J, 3), NaN where the joint has no End Site
    channels: list[list[str]]  # per joint, canonical channel names in file order
    motion: np.ndarray  # (F, C) all channel values
    frame_time: float
    warnings: list[str] = field(default_factory=list)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def frames(self) -> int:
        return len(self.motion)

    def channel_columns(self) -> np.ndarray:
        """(J, 6) motion column of each joint's X/Y/Z position and X/Y/Z rotation, -1 if absent."""
        cols = np.full((len(self.names), 6), -1, dtype=np.int64)
        c = 0
        for j, chans in enumerate(self.channels):
            for name in chans:
                cols[j, CHANNEL_NAMES.index(name)] = c
                c += 1
        return cols

    def rotation_order(self, joint: int) -> str:
        """Axes of the joint's rotation channels in file order, e.g. "ZYX"."""
        return "".join(ch[0] for ch in self.channels[joint] if ch.endswith("rotation"))


def read_bvh(path: str | os.PathLike) -> BVHFile:
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise CourtsideError(f"cannot read file ({exc.strerror or exc})", path) from None
    return parse_bvh(data, path)


def _decode(data: bytes, path) -> str:
    if not data.strip():
        raise CourtsideError("file is empty", path)
    if b"\0" in data:
        raise CourtsideError("binary data, not a BVH text file", path)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")  # joint names from old tools; any byte decodes


def parse_bvh(data: bytes | str, path: str | os.PathLike = "<bvh>") -> BVHFile:
    path = os.fspath(path)
    text = _decode(data, path) if isinstance(data, (bytes, bytearray)) else data
    if not text.strip():
        raise CourtsideError("file is empty", path)
    lines = text.splitlines()
    longest = max(range(len(lines)), key=lambda i: len(lines[i]))
    if len(lines[longest]) > MAX_LINE_CHARS:
        raise CourtsideError(
            f"line is {len(lines[longest]):,} characters long (limit {MAX_LINE_CHARS:,}); not a BVH file?",
            path, longest + 1)
    hierarchy, motion_line = _parse_hierarchy(lines, path)
    motion, frame_time, warnings = _parse_motion(lines, motion_line, sum(map(len, hierarchy["channels"])), path)
    return BVHFile(path=path, motion=motion, frame_time=frame_time, warnings=warnings, **hierarchy)


def _numbers(tokens: list[str], count: int, what: str, path, lineno) -> list[float]:
    if len(tokens) != count:
        raise CourtsideError(f"{what} needs {count} numbers, found {len(tokens)}", path, lineno)
    try:
        values = [float(t) for t in tokens]
    except ValueError:
        bad = next(t for t in tokens if not _is_float(t))
        raise CourtsideError(f"{what}: '{bad[:40]}' is not a number", path, lineno) from None
    if not all(np.isfinite(values)):
        raise CourtsideError(f"{what}: value is NaN or infinite", path, lineno)
    return values


def _is_float(token: str) -> bool:
    if "_" in token:  # Python's float() accepts 1_000; a BVH reader must not
        return False
    try:
        float(token)
        return True
    except ValueError:
        return False


def _parse_hierarchy(lines: list[str], path):
    names, parents, offsets, tails, channels = [], [], [], [], []
    stack: list[int] = []  # open joints; -2 marks an open End Site
    pending = None  # joint (or End Site) declared, waiting for its "{"
    i = 0
    n = len(lines)
    while i < n and not lines[i].strip():
        i += 1
    if i == n or lines[i].split()[0].upper() != "HIERARCHY":
        raise CourtsideError("expected HIERARCHY at the start of the file", path, i + 1 if i < n else None)
    i += 1
    while i < n:
        lineno = i + 1
        tokens = lines[i].split()
        i += 1
        if not tokens:
            continue
        key = tokens[0].upper()
        if key == "MOTION":
            if stack or pending is not None:
                raise CourtsideError("MOTION before the hierarchy is closed (missing '}')", path, lineno)
            if not names:
                raise CourtsideError("hierarchy has no joints", path, lineno)
            return dict(names=names, parents=parents, offsets=np.array(offsets), tails=np.array(tails),
                        channels=channels), i
        if key in ("ROOT", "JOINT"):
            if pending is not None:
                raise CourtsideError("expected '{' after the joint name", path, lineno)
            if key == "JOINT" and not stack:
                raise CourtsideError("JOINT outside of a ROOT", path, lineno)
            if stack and stack[-1] == -2:
                raise CourtsideError("JOINT inside an End Site", path, lineno)
            rest = tokens[1:]
            opens = bool(rest) and rest[-1] == "{"
            rest = rest[:-1] if opens else rest
            if not rest:
                raise CourtsideError(f"{key} without a name", path, lineno)
            name = " ".join(rest)
            if name in names:
                raise CourtsideError(f"duplicate joint name '{name}'", path, lineno)
            if len(names) >= MAX_JOINTS:
                raise CourtsideError(f"more than {MAX_JOINTS} joints", path, lineno)
            names.append(name)
            parents.append(stack[-1] if stack else -1)
            offsets.append(None)
            tails.append([np.nan] * 3)
            channels.append(None)
            pending = len(names) - 1
            if opens:
                stack.append(pending)
                pending = None
        elif key == "END":
            if not stack or stack[-1] == -2:
                raise CourtsideError("End Site outside of a joint", path, lineno)
            if pending is not None:
                raise CourtsideError("expected '{' after the joint name", path, lineno)
            pending = -2
            if tokens[-1] == "{":
                stack.append(-2)
                pending = None
        elif key == "{":
            if pending is None:
                raise CourtsideError("'{' without a joint", path, lineno)
            stack.append(pending)
            pending = None
        elif key == "}":
            if not stack:
                raise CourtsideError("unbalanced '}'", path, lineno)
            j = stack.pop()
            if j >= 0 and (offsets[j] is None or channels[j] is None):
                missing = "OFFSET" if offsets[j] is None else "CHANNELS"
                raise CourtsideError(f"joint '{names[j]}' has no {missing}", path, lineno)
        elif key == "OFFSET":
            if not stack:
                raise CourtsideError("OFFSET outside of a joint", path, lineno)
            values = _numbers(tokens[1:], 3, "OFFSET", path, lineno)
            if stack[-1] == -2:
                tails[stack[-2]] = values
            else:
                offsets[stack[-1]] = values
        elif key == "CHANNELS":
            if not stack or stack[-1] == -2:
                raise CourtsideError("CHANNELS outside of a joint", path, lineno)
            channels[stack[-1]] = _parse_channels(tokens, path, lineno)
        else:
            raise CourtsideError(f"unexpected '{tokens[0][:40]}' in the hierarchy", path, lineno)
    raise CourtsideError("no MOTION section", path)


def _parse_channels(tokens, path, lineno) -> list[str]:
    try:
        count = int(tokens[1])
    except (IndexError, ValueError):
        raise CourtsideError("CHANNELS needs a count", path, lineno) from None
    names = tokens[2:]
    if count != len(names) or not 0 <= count <= 6:
        raise CourtsideError(f"CHANNELS says {count} channels but lists {len(names)}", path, lineno)
    canonical = []
    for name in names:
        index = _CHANNEL_LOOKUP.get(name.lower())
        if index is None:
            raise CourtsideError(f"unknown channel '{name[:40]}'", path, lineno)
        if CHANNEL_NAMES[index] in canonical:
            raise CourtsideError(f"channel '{name}' listed twice", path, lineno)
        canonical.append(CHANNEL_NAMES[index])
    return canonical


def _header_value(lines, i, label, path):
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i == len(lines):
        raise CourtsideError(f"MOTION section ends before '{label}'", path, i)
    line = lines[i].strip()
    if not line.lower().startswith(label.lower()):
        raise CourtsideError(f"expected '{label}'", path, i + 1)
    return line[len(label):].strip(), i + 1


def _parse_motion(lines, i, channel_count, path):
    value, i = _header_value(lines, i, "Frames:", path)
    try:
        frames = int(value)
    except ValueError:
        raise CourtsideError(f"frame count '{value[:40]}' is not a whole number", path, i) from None
    if frames <= 0:
        raise CourtsideError(f"the file declares {frames} frames; a clip needs at least one", path, i)
    value, i = _header_value(lines, i, "Frame Time:", path)
    try:
        frame_time = float(value)
    except ValueError:
        raise CourtsideError(f"frame time '{value[:40]}' is not a number", path, i) from None
    if not np.isfinite(frame_time) or frame_time <= 0:
        raise CourtsideError(f"frame time must be a positive number, found {value}", path, i)
    first = i
    body = lines[first:first + frames]
    warnings = []
    extra = [k for k, line in enumerate(lines[first + frames:]) if line.strip()]
    if extra:
        warnings.append(f"{len(extra)} lines after the declared {frames} frames were ignored")
    while body and not body[-1].strip():  # tolerate blank lines only at the end
        body.pop()
    if len(body) < frames:
        raise CourtsideError(f"the file declares {frames} frames but has {len(body)} (truncated?)", path,
                             first + len(body) + 1)
    if channel_count == 0:
        return np.zeros((frames, 0)), frame_time, warnings
    text = " ".join(body)
    # np.fromstring parses in C and stops early at anything that is not a number; the count check
    # catches that (and a wrong number of values), then a slow pass names the line. NaN and inf
    # parse, and are rejected just below.
    with warnings_module.catch_warnings():
        warnings_module.simplefilter("ignore", DeprecationWarning)
        values = np.fromstring(text, dtype=np.float64, sep=" ")
    if len(values) != frames * channel_count:
        tokens = text.split()
        if len(tokens) != frames * channel_count:
            _raise_bad_count(body, channel_count, first, path)
        _raise_bad_number(body, first, path)
    motion = values.reshape(frames, channel_count)
    bad = ~np.isfinite(motion)
    if bad.any():
        row = int(np.argmax(bad.any(axis=1)))
        raise CourtsideError("value is NaN or infinite", path, first + row + 1)
    return motion, frame_time, warnings


def _raise_bad_count(body, channel_count, first, path):
    for k, line in enumerate(body):
        count = len(line.split())
        if count != channel_count:
            raise CourtsideError(f"expected {channel_count} values (one per channel), found {count}", path,
                                 first + k + 1)
    raise CourtsideError("wrong number of values in the MOTION section", path)  # unreachable guard


def _raise_bad_number(body, first, path):
    for k, line in enumerate(body):
        for token in line.split():
            if not _is_float(token):
                raise CourtsideError(f"'{token[:40]}' is not a number", path, first + k + 1)
    raise CourtsideError("MOTION section holds values that are not numbers", path)


def format_bvh(names, parents, offsets, channels, motion, frame_time, tails=None) -> str:
    """BVH text for a hierarchy and motion (channels per joint in CHANNEL_NAMES spelling)."""
    children = {j: [] for j in range(-1, len(names))}
    for j, p in enumerate(parents):
        children[p].append(j)
    out = ["HIERARCHY"]

    def emit(j, depth):
        pad = "\t" * depth
        out.append(f"{pad}{'ROOT' if parents[j] < 0 else 'JOINT'} {names[j]}")
        out.append(pad + "{")
        out.append(pad + "\tOFFSET " + " ".join(f"{v:.6f}" for v in offsets[j]))
        out.append(pad + f"\tCHANNELS {len(channels[j])} " + " ".join(channels[j]))
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            tail = tails[j] if tails is not None and not np.isnan(tails[j][0]) else (0.0, 0.0, 0.0)
            out.extend([pad + "\tEnd Site", pad + "\t{", pad + "\t\tOFFSET " + " ".join(f"{v:.6f}" for v in tail),
                        pad + "\t}"])
        out.append(pad + "}")

    for root in children[-1]:
        emit(root, 0)
    out += ["MOTION", f"Frames: {len(motion)}", f"Frame Time: {frame_time:.7f}"]
    out += [" ".join(f"{v:.6f}" for v in row) for row in np.asarray(motion)]
    return "\n".join(out) + "\n"
