"""BVH reading (and writing) for real-world files.

Handles any channel order and rotation order, position channels on any joint, End Sites, several
roots, joint names with spaces (3ds Max "Bip01 L Thigh"), CRLF, tabs, runs of spaces and
scientific notation. Every problem raises CourtsideError naming the file, the line and what is
wrong. The MOTION block is streamed: parsed by numpy a chunk of text at a time into one array
allocated for the declared frames (bounded by what the file's size can hold), so memory stays near
the motion's own size. Implausible files are errors, not clips: a frame time outside 1e-4 to 1 s,
values beyond 1e6 file units, more than MAX_JOINT_FRAMES joint-frames.
"""
from __future__ import annotations

import io
import os
import re
import warnings as warnings_module
from dataclasses import dataclass, field

import numpy as np

from .errors import CourtsideError

CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CHANNEL_LOOKUP = {name.lower(): i for i, name in enumerate(CHANNEL_NAMES)}
MAX_LINE_CHARS = 1_000_000  # a MOTION line of 10,000 channels is ~150 k characters
MAX_JOINTS = 4096
MAX_VALUE = 1e6  # file units: beyond a kilometre in cm, a million degrees; no capture holds such values
MIN_FRAME_TIME, MAX_FRAME_TIME = 1e-4, 1.0  # seconds: 10,000 fps down to 1 fps
MAX_JOINT_FRAMES = 30_000_000  # frames x joints: ~1.7 GB of clip arrays (31 joints: 2.2 h at 120 fps)
HEADER_LIMIT = 16 << 20  # the hierarchy and the MOTION header must fit in the first 16 MB
CHUNK_BYTES = 8 << 20  # MOTION text parsed per step
_LINE_BREAK = re.compile(rb"\r\n|\r|\n")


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
    """Read a BVH file, streaming its MOTION block into one preallocated array (memory ~ the motion)."""
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise CourtsideError(f"cannot read file ({exc.strerror or exc})", path) from None
    with f:
        try:
            return _parse_stream(f, os.fstat(f.fileno()).st_size, os.fspath(path))
        except OSError as exc:
            raise CourtsideError(f"cannot read file ({exc.strerror or exc})", path) from None


def parse_bvh(data: bytes | str, path: str | os.PathLike = "<bvh>") -> BVHFile:
    """The same reader as `read_bvh`, on the file's content."""
    if isinstance(data, str):
        data = data.encode("utf-8", "surrogatepass")
    return _parse_stream(io.BytesIO(data), len(data), os.fspath(path))


def _decode(data: bytes) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")  # joint names from old tools; any byte decodes


def _header_lines(block: bytes, complete: bool, path) -> tuple[list[str], int, bool]:
    """(lines up to the 'Frame Time:' line, byte offset after it, whether that line was reached).
    Line breaks are LF, CRLF or CR, as in the MOTION block; `complete`: the block is the whole file."""
    raw, pos, after_motion = [], 0, -1
    for start, end in _breaks(block, complete):
        line = block[pos:start]
        pos = end
        if len(line) > MAX_LINE_CHARS:
            raise CourtsideError(f"line is {len(line):,} characters long (limit {MAX_LINE_CHARS:,}); not a BVH file?",
                                 path, len(raw) + 1)
        raw.append(line)
        tokens = line.split()
        if after_motion < 0:
            if tokens and tokens[0].upper() == b"MOTION":
                after_motion = 0
        elif tokens:
            after_motion += 1
            if after_motion == 2:  # "Frames:" and "Frame Time:" read
                break
    return _decode(b"\n".join(raw)).split("\n"), pos, after_motion == 2


def _breaks(block: bytes, complete: bool):
    """(start, end) of each line break, lazily (the header is read without touching the MOTION
    lines); the end of a complete file ends its last line."""
    end = 0
    for match in _LINE_BREAK.finditer(block):
        end = match.end()
        yield match.start(), end
    if complete and end < len(block):
        yield len(block), len(block)


def _parse_stream(f, size: int, path: str) -> BVHFile:
    block = f.read(HEADER_LIMIT)
    if not block.strip():
        raise CourtsideError("file is empty", path)
    if b"\0" in block:
        raise CourtsideError("binary data, not a BVH text file", path)
    complete = len(block) >= size
    lines, offset, found = _header_lines(block, complete, path)
    if not found and not complete:
        raise CourtsideError(f"no MOTION section with 'Frames:' and 'Frame Time:' in the first "
                             f"{HEADER_LIMIT >> 20} MB; not a BVH file?", path)
    hierarchy, motion_line = _parse_hierarchy(lines, path)
    frames, frame_time = _parse_header(lines, motion_line, path)
    channel_count = sum(map(len, hierarchy["channels"]))
    if channel_count == 0:
        raise CourtsideError("the hierarchy has no channels: nothing in it moves", path, motion_line)
    joint_frames = frames * len(hierarchy["names"])
    if joint_frames > MAX_JOINT_FRAMES:
        raise CourtsideError(f"the file declares {frames:,} frames of {len(hierarchy['names'])} joints "
                             f"({joint_frames:,} joint-frames, limit {MAX_JOINT_FRAMES:,}); split the file",
                             path, motion_line)
    motion, warnings = _read_motion(block[offset:], f, max(size - offset, 0), frames, channel_count,
                                    len(lines) + 1, path)
    return BVHFile(path=path, motion=motion, frame_time=frame_time, warnings=warnings, **hierarchy)


def _numbers(tokens: list[str], count: int, what: str, path, lineno) -> list[float]:
    if len(tokens) != count:
        raise CourtsideError(f"{what} needs {count} numbers, found {len(tokens)}", path, lineno)
    bad = next((t for t in tokens if not _is_float(t)), None)
    if bad is not None:
        raise CourtsideError(f"{what}: '{bad[:40]}' is not a number", path, lineno)
    values = [float(t) for t in tokens]
    if not all(np.isfinite(values)):
        raise CourtsideError(f"{what}: value is NaN or infinite", path, lineno)
    big = next((v for v in values if abs(v) > MAX_VALUE), None)
    if big is not None:
        raise CourtsideError(f"{what}: value {big:g} is beyond +-{MAX_VALUE:g}; not motion capture data?", path, lineno)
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
    line = " ".join(lines[i].split())  # "Frame\tTime:" and runs of spaces read like "Frame Time:"
    if not line.lower().startswith(label.lower()):
        raise CourtsideError(f"expected '{label}'", path, i + 1)
    return line[len(label):].strip(), i + 1


def _parse_header(lines, i, path) -> tuple[int, float]:
    value, i = _header_value(lines, i, "Frames:", path)
    try:
        frames = int(value)
    except ValueError:
        raise CourtsideError(f"frame count '{value[:40]}' is not a whole number", path, i) from None
    if frames <= 0:
        raise CourtsideError(f"the file declares {frames} frames; a clip needs at least one", path, i)
    value, i = _header_value(lines, i, "Frame Time:", path)
    if not _is_float(value):
        raise CourtsideError(f"frame time '{value[:40]}' is not a number", path, i)
    frame_time = float(value)
    # A frame time of 1e-9 s would make every fps-sized window (smoothing kernels, filters) huge.
    if not (np.isfinite(frame_time) and MIN_FRAME_TIME <= frame_time <= MAX_FRAME_TIME):
        raise CourtsideError(f"frame time must be a positive number of seconds from {MIN_FRAME_TIME:g} to "
                             f"{MAX_FRAME_TIME:g} (1 to 10,000 frames per second), found {value[:40]}", path, i)
    return frames, frame_time


# Bytes numpy's parser (and str.split) treat as separators; line breaks are LF, CR and CRLF.
_SPACE = np.zeros(256, dtype=bool)
_SPACE[list(b" \t\n\r\x0b\x0c")] = True


def _read_motion(first: bytes, f, size: int, frames: int, channels: int, first_line: int, path):
    """(motion (frames, channels) float64, warnings): the MOTION lines, a chunk of text at a time.

    The array is allocated once, never larger than the file can fill (a line of C values takes at
    least 2C bytes), so a header declaring a billion frames costs nothing before the truncation error.
    """
    rows = min(frames, (size + 1) // (2 * channels))
    motion = np.empty((rows, channels))
    state = _MotionState(motion, frames, channels, path)
    carry = b""
    chunk = first
    line = first_line
    while True:
        data = carry + chunk if carry else chunk
        eof = not chunk or len(data) == 0
        if not eof:
            # A final CR may be half of a CRLF: that line waits for the next chunk.
            stop = len(data) - 1 if data.endswith(b"\r") else len(data)
            cut = max(data.rfind(b"\n", 0, stop), data.rfind(b"\r", 0, stop)) + 1
            if cut <= 0:
                carry = data
                if len(carry) > MAX_LINE_CHARS:
                    raise CourtsideError(f"line is over {MAX_LINE_CHARS:,} characters long; not a BVH file?",
                                         path, line)
                chunk = f.read(CHUNK_BYTES)
                continue
            carry = data[cut:]
            data = data[:cut]
        line = state.feed(data, line, final=eof)
        if eof:
            break
        chunk = f.read(CHUNK_BYTES)
    return state.finish(first_line)


class _MotionState:
    """Lines of the MOTION block fed chunk by chunk: value rows, blank lines, lines past the end."""

    def __init__(self, motion, frames, channels, path):
        self.motion, self.frames, self.channels, self.path = motion, frames, channels, path
        self.filled = 0  # rows written
        self.slots = 0  # lines consumed of the declared frames (rows, and blank lines once one is seen)
        self.blank_line = None  # first blank line inside the declared frames (fine only if nothing follows)
        self.extra = 0  # non-blank lines after the declared frames

    def feed(self, data: bytes, line: int, final: bool) -> int:
        """Take whole lines (`data` ends at a line break unless `final`); returns the next line number."""
        if not data:
            return line
        a = np.frombuffer(data, dtype=np.uint8)
        nxt = np.empty_like(a)
        nxt[:-1], nxt[-1] = a[1:], 0
        ends = np.flatnonzero((a == 10) | ((a == 13) & (nxt != 10)))
        if final and (len(ends) == 0 or ends[-1] != len(a) - 1):
            ends = np.append(ends, len(a))
        starts = np.concatenate([[0], ends[:-1] + 1])
        longest = int(np.argmax(ends - starts))
        if ends[longest] - starts[longest] > MAX_LINE_CHARS:
            raise CourtsideError(f"line is {int(ends[longest] - starts[longest]):,} characters long "
                                 f"(limit {MAX_LINE_CHARS:,}); not a BVH file?", self.path, line + longest)
        space = _SPACE[a]
        token = ~space
        token[1:] &= space[:-1]
        first_chars = np.flatnonzero(token)
        counts = np.searchsorted(first_chars, ends) - np.searchsorted(first_chars, starts)
        m = min(len(counts), self.frames - self.slots)
        if m > 0:
            self._rows(data, starts[:m], ends[:m], counts[:m], line)
        self.extra += int(np.count_nonzero(counts[max(m, 0):]))
        return line + len(counts)

    def _rows(self, data, starts, ends, counts, line):
        c = self.channels
        if self.blank_line is not None:
            if counts.any():
                self._count_error(0, self.blank_line)
            self.slots += len(counts)
            return
        bad = np.flatnonzero(counts != c)
        k = int(bad[0]) if len(bad) else len(counts)
        if k:
            text = data[starts[0]:ends[k - 1]]
            with warnings_module.catch_warnings():
                warnings_module.simplefilter("ignore", DeprecationWarning)
                values = np.fromstring(text, dtype=np.float64, sep=" ")
            if len(values) != k * c:  # numpy stopped at something that is not a number: name it
                self._number_error(data, starts[:k], ends[:k], line)
            values = values.reshape(k, c)
            out_of_range = ~(np.abs(values) <= MAX_VALUE)  # NaN too
            if out_of_range.any():
                row = int(np.argmax(out_of_range.any(axis=1)))
                value = values[row][out_of_range[row]][0]
                problem = ("value is NaN or infinite" if not np.isfinite(value) else
                           f"value {value:g} is beyond +-{MAX_VALUE:g}; not motion capture data?")
                raise CourtsideError(problem, self.path, line + row)
            if self.filled + k > len(self.motion):  # only if the file grew while it was read
                raise CourtsideError("the file changed while it was read", self.path, line)
            self.motion[self.filled:self.filled + k] = values
            self.filled += k
        self.slots += k
        if k < len(counts):
            if counts[k]:
                self._count_error(int(counts[k]), line + k)
            self.blank_line = line + k
            self._rows(data, starts[k + 1:], ends[k + 1:], counts[k + 1:], line + k + 1)
            self.slots += 1

    def _count_error(self, found, line):
        raise CourtsideError(f"expected {self.channels} values (one per channel), found {found}", self.path, line)

    def _number_error(self, data, starts, ends, line):
        for k, (s, e) in enumerate(zip(starts, ends)):
            for token in data[s:e].split():
                if not _is_float(token.decode("latin-1")):
                    raise CourtsideError(f"'{token.decode('latin-1')[:40]}' is not a number", self.path, line + k)
        raise CourtsideError("MOTION section holds values that are not numbers", self.path, line)

    def finish(self, first_line):
        if self.filled < self.frames:
            raise CourtsideError(f"the file declares {self.frames} frames but has {self.filled} (truncated?)",
                                 self.path, first_line + self.filled)
        warnings = []
        if self.extra:
            warnings.append(f"{self.extra} lines after the declared {self.frames} frames were ignored")
        return self.motion, warnings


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
