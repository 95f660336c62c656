"""Implausible BVH files are named errors on every path (inspect, analyze, the core reader), and the
streaming reader gives the same clip whatever its chunk size or the file's line endings."""
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import addon.core.bvh as bvh_mod
from addon.core.analysis import analyze_clip
from addon.core.bvh import parse_bvh, read_bvh
from addon.core.errors import CourtsideError
from addon.core.library import load_clip

REPO = Path(__file__).resolve().parents[1]


def cmu_text(cmu, name="06_02.bvh") -> str:
    return (cmu / name).read_text()


def variant(cmu, kind: str) -> bytes:
    """A hostile or reformatted copy of CMU 06_02."""
    text = cmu_text(cmu)
    lines = text.splitlines()
    ft = next(i for i, l in enumerate(lines) if l.startswith("Frame Time"))
    if kind == "crlf_tab":  # CRLF, and every space a tab (also inside "Frame Time:")
        return text.replace("\n", "\r\n").replace(" ", "\t").encode()
    if kind == "cr_only":
        return text.replace("\n", "\r").encode()
    if kind == "value_1e300":
        row = lines[ft + 5].split()
        row[5] = "1e300"
        lines[ft + 5] = " ".join(row)
    elif kind == "offset_1e300":
        k = next(i for i, l in enumerate(lines) if "OFFSET" in l)
        lines[k] = "\tOFFSET 1e300 0 0"
    elif kind == "frame_time_1e-9":
        lines[ft] = "Frame Time: 1e-9"
    elif kind == "frame_time_2":
        lines[ft] = "Frame Time: 2"
    elif kind == "one_frame":
        lines[ft - 1] = "Frames: 1"
        lines = lines[:ft + 2]
    elif kind == "billion_frames":
        lines[ft - 1] = "Frames: 1000000000"
    return ("\n".join(lines) + "\n").encode()


HOSTILE = {  # kind -> (line of the error or None, words of the problem)
    "value_1e300": (None, "beyond +-1e+06"),
    "offset_1e300": (None, "beyond +-1e+06"),
    "frame_time_1e-9": (None, "frame time must be a positive number of seconds from 0.0001 to 1"),
    "frame_time_2": (None, "frame time must be"),
    "billion_frames": (None, "joint-frames"),
}


@pytest.mark.parametrize("kind", sorted(HOSTILE))
def test_implausible_files_are_named_errors(tmp_path, cmu, kind):
    path = tmp_path / f"{kind}.bvh"
    path.write_bytes(variant(cmu, kind))
    with pytest.raises(CourtsideError) as info:
        read_bvh(path)
    assert HOSTILE[kind][1] in info.value.problem and info.value.path == str(path) and info.value.line


def test_declared_frames_beyond_the_file_allocate_nothing_big(tmp_path, cmu):
    text = cmu_text(cmu).replace("Frames: 722", "Frames: 900000")  # 29 M joint-frames: under the limit
    with pytest.raises(CourtsideError, match="declares 900000 frames but has 722"):
        parse_bvh(text, "x.bvh")


@pytest.mark.parametrize("kind", ["crlf_tab", "cr_only"])
def test_line_endings_and_tabs_read_the_same(cmu, kind):
    ref = read_bvh(cmu / "06_02.bvh")
    other = parse_bvh(variant(cmu, kind), "x.bvh")
    assert other.names == ref.names and np.array_equal(other.motion, ref.motion)
    assert other.frame_time == ref.frame_time


@pytest.mark.parametrize("chunk", [64, 1000, 4097])
def test_chunked_reading_equals_one_pass(monkeypatch, cmu, chunk):
    ref = read_bvh(cmu / "06_02.bvh")
    data = (cmu / "06_02.bvh").read_bytes()
    monkeypatch.setattr(bvh_mod, "CHUNK_BYTES", chunk)
    for raw in (data, data.replace(b"\n", b"\r\n"), data.replace(b"\n", b"\r")):
        # the MOTION lines come from later reads
        monkeypatch.setattr(bvh_mod, "HEADER_LIMIT", raw.index(b"Frame Time") + 40)
        got = parse_bvh(raw, "x.bvh")
        np.testing.assert_array_equal(got.motion, ref.motion)


def test_errors_in_later_chunks_name_the_right_line(monkeypatch, cmu):
    lines = cmu_text(cmu).splitlines()
    ft = next(i for i, l in enumerate(lines) if l.startswith("Frame Time"))
    row = lines[ft + 600].split()
    row[7] = "abc"
    lines[ft + 600] = " ".join(row)
    monkeypatch.setattr(bvh_mod, "CHUNK_BYTES", 5000)
    with pytest.raises(CourtsideError, match="'abc' is not a number") as info:
        parse_bvh("\n".join(lines) + "\n", "x.bvh")
    assert info.value.line == ft + 601


def test_blank_line_inside_the_motion(cmu):
    lines = cmu_text(cmu).splitlines()
    ft = next(i for i, l in enumerate(lines) if l.startswith("Frame Time"))
    lines[ft + 10] = ""
    with pytest.raises(CourtsideError, match="expected 96 values .* found 0") as info:
        parse_bvh("\n".join(lines) + "\n", "x.bvh")
    assert info.value.line == ft + 11


def test_one_frame_clip_is_too_short_to_analyse(tmp_path, cmu):
    path = tmp_path / "one.bvh"
    path.write_bytes(variant(cmu, "one_frame"))
    clip = load_clip(path)
    assert clip.frames == 1
    with pytest.raises(CourtsideError, match=r"too short to analyse: 1 frame \(0.008 s at 120 fps\); at least \d+ are needed") as info:
        analyze_clip(clip)
    assert info.value.path == str(path)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "courtside", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=300)


def test_inspect_and_analyze_agree_on_hostile_files(tmp_path, cmu):
    for kind in ["crlf_tab", "value_1e300", "frame_time_1e-9", "one_frame"]:
        path = tmp_path / f"{kind}.bvh"
        path.write_bytes(variant(cmu, kind))
    inspect = _cli("inspect", str(tmp_path))
    analyze = _cli("analyze", "--dry-run", str(tmp_path))
    for run in (inspect, analyze):
        assert "Traceback" not in run.stderr, run.stderr
    errors = {cmd: set(re.findall(r"error: (.*)", run.stderr)) for cmd, run in (("inspect", inspect),
                                                                                 ("analyze", analyze))}
    for kind in ["value_1e300", "frame_time_1e-9"]:
        line = next(e for e in errors["inspect"] if f"{kind}.bvh" in e)
        assert line in errors["analyze"]  # the same named error from both commands
    assert "crlf_tab.bvh" not in inspect.stderr and "crlf_tab.bvh" not in analyze.stderr  # read fine
    assert any("one_frame.bvh" in e and "too short" in e for e in errors["analyze"])
