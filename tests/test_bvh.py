"""BVH reading: real-world syntax, values against an independent reference, and bad input."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from addon.core.bvh import MAX_LINE_CHARS, format_bvh, parse_bvh, read_bvh
from addon.core.clip import clip_from_bvh
from addon.core.errors import CourtsideError

# CRLF, tabs, runs of spaces, scientific notation, a name with spaces, position channels on a
# non-root joint (only Z), mixed rotation orders, an End Site and a second root.
TRICKY = (
    "HIERARCHY\r\n"
    "ROOT Hips\r\n{\r\n"
    "\tOFFSET 0 1e0 0\r\n"
    "\tCHANNELS 6 Xposition Yposition Zposition Xrotation Zrotation Yrotation\r\n"
    "\tJOINT Bip01 L Thigh\r\n\t{\r\n"
    "\t\tOFFSET   0.1\t-4.0E-1  0\r\n"
    "\t\tCHANNELS 3 Yrotation Xrotation Zrotation\r\n"
    "\t\tEnd Site\r\n\t\t{\r\n\t\t\tOFFSET 0 -0.4 0\r\n\t\t}\r\n"
    "\t}\r\n"
    "\tJOINT Slider\r\n\t{\r\n"
    "\t\tOFFSET 0 0.2 0.05\r\n"
    "\t\tCHANNELS 4 Zposition Zrotation Yrotation Xrotation\r\n"
    "\t\tEnd Site\r\n\t\t{\r\n\t\t\tOFFSET 0 0.1 0\r\n\t\t}\r\n"
    "\t}\r\n"
    "}\r\n"
    "ROOT Ball\r\n{\r\n\tOFFSET 0 0 0\r\n\tCHANNELS 3 Xposition Yposition Zposition\r\n"
    "\tEnd Site\r\n\t{\r\n\t\tOFFSET 0 0.24 0\r\n\t}\r\n}\r\n"
    "MOTION\r\n"
    "Frames: 2\r\n"
    "Frame Time: 3.3333333e-02\r\n"
    "0.5 1.0 -0.25 10 20 30\t  5 -15 25   0.3 40 -50 60   1 2 3\r\n"
    "1.5e0 0.9 0 -10 0 90 0 0 0 -0.1 0 0 0 2.5 0.12 1.0\r\n"
)


def reference_world(names_rot_orders, frame_values):
    """World positions (file axes) by 4x4 matrices from scipy, for the TRICKY hierarchy."""
    hips, thigh, slider, ball = frame_values
    m_hips = np.eye(4)
    m_hips[:3, :3] = Rotation.from_euler("XZY", hips[3:], degrees=True).as_matrix()
    m_hips[:3, 3] = hips[:3]
    m_thigh = np.eye(4)
    m_thigh[:3, :3] = Rotation.from_euler("YXZ", thigh, degrees=True).as_matrix()
    m_thigh[:3, 3] = [0.1, -0.4, 0]
    m_slider = np.eye(4)
    m_slider[:3, :3] = Rotation.from_euler("ZYX", slider[1:], degrees=True).as_matrix()
    m_slider[:3, 3] = [0, 0.2, slider[0]]  # only Z is animated; X, Y keep the offset
    return np.array([m_hips[:3, 3], (m_hips @ m_thigh)[:3, 3], (m_hips @ m_slider)[:3, 3], ball])


def test_tricky_file_parses_and_matches_reference():
    bvh = parse_bvh(TRICKY.encode(), "tricky.bvh")
    assert bvh.names == ["Hips", "Bip01 L Thigh", "Slider", "Ball"]
    assert bvh.parents == [-1, 0, 0, -1]
    assert bvh.rotation_order(0) == "XZY" and bvh.rotation_order(1) == "YXZ" and bvh.rotation_order(3) == ""
    assert bvh.frames == 2 and bvh.frame_time == pytest.approx(1 / 30)
    np.testing.assert_allclose(bvh.tails[1], [0, -0.4, 0])
    clip = clip_from_bvh(bvh, unit_scale=1.0)
    assert clip.fps == 30.0
    world = clip.world_positions()
    for f, row in enumerate(bvh.motion):
        values = (row[0:6], row[6:9], row[9:13], row[13:16])
        ref = reference_world(None, values)
        ref_blender = np.stack([ref[:, 0], -ref[:, 2], ref[:, 1]], axis=-1)  # Y up -> Z up
        np.testing.assert_allclose(world[f], ref_blender, atol=1e-12)


def test_round_trip_through_writer(cmu):
    bvh = read_bvh(cmu / "06_02.bvh")
    text = format_bvh(bvh.names, bvh.parents, bvh.offsets, bvh.channels, bvh.motion[:20], bvh.frame_time, bvh.tails)
    again = parse_bvh(text, "again.bvh")
    assert again.names == bvh.names and again.channels == bvh.channels
    np.testing.assert_allclose(again.motion, bvh.motion[:20], atol=1e-6)
    np.testing.assert_allclose(again.offsets, bvh.offsets, atol=1e-6)


def test_cmu_file_facts(cmu):
    bvh = read_bvh(cmu / "06_13.bvh")
    assert bvh.frames == 4906 and len(bvh.names) == 31 and bvh.motion.shape == (4906, 96)
    assert bvh.rotation_order(5) == "ZYX"


GOOD_HEAD = "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n"
GOOD_TAIL = "End Site\n{\nOFFSET 0 1 0\n}\n}\n"


def motion(lines, frames=None):
    frames = len(lines) if frames is None else frames
    return f"MOTION\nFrames: {frames}\nFrame Time: 0.0333333\n" + "".join(l + "\n" for l in lines)


BAD_FILES = {
    "truncated": (GOOD_HEAD + GOOD_TAIL + motion(["0 0 0", "1 1 1"], frames=5), "declares 5 frames but has 2", 16),
    "value count": (GOOD_HEAD + GOOD_TAIL + motion(["0 0 0", "1 1"]), "expected 3 values", 15),
    "nan": (GOOD_HEAD + GOOD_TAIL + motion(["0 0 0", "1 nan 1"]), "NaN or infinite", 15),
    "inf": (GOOD_HEAD + GOOD_TAIL + motion(["inf 0 0"]), "NaN or infinite", 14),
    "not a number": (GOOD_HEAD + GOOD_TAIL + motion(["0 0 0", "1 abc 1"]), "'abc' is not a number", 15),
    "no motion": (GOOD_HEAD + GOOD_TAIL, "no MOTION section", None),
    "zero frames": (GOOD_HEAD + GOOD_TAIL + motion([], frames=0), "declares 0 frames", 12),
    "unknown channel": (GOOD_HEAD.replace("Zposition", "Wposition") + GOOD_TAIL + motion(["0 0 0"]),
                        "unknown channel 'Wposition'", 5),
    "duplicate names": (GOOD_HEAD + "JOINT Hips\n{\nOFFSET 0 1 0\nCHANNELS 0\n}\n}\n" + motion(["0 0 0"]),
                        "duplicate joint name 'Hips'", 6),
    "empty": ("", "file is empty", None),
    "whitespace only": (" \n\t\r\n", "file is empty", None),
    "binary garbage": (bytes(range(256)) * 8, "binary data", None),
    "long line": (GOOD_HEAD + GOOD_TAIL + motion(["0 " * (MAX_LINE_CHARS // 2 + 10)]), "characters long", 14),
    "offset count": (GOOD_HEAD.replace("OFFSET 0 0 0", "OFFSET 0 0") + GOOD_TAIL + motion(["0 0 0"]),
                     "OFFSET needs 3 numbers, found 2", 4),
    "no hierarchy": ("ROOT Hips\n", "expected HIERARCHY", 1),
    "unbalanced": (GOOD_HEAD + GOOD_TAIL + "}\n" + motion(["0 0 0"]), "unbalanced '}'", 11),
    "unclosed": (GOOD_HEAD + motion(["0 0 0"]), "MOTION before the hierarchy is closed", 6),
    "bad frame time": (GOOD_HEAD + GOOD_TAIL + "MOTION\nFrames: 1\nFrame Time: -1\n0 0 0\n", "positive", 13),
    "frames word": (GOOD_HEAD + GOOD_TAIL + "MOTION\nFrames: lots\nFrame Time: 0.1\n0 0 0\n", "whole number", 12),
    "channel count": (GOOD_HEAD.replace("CHANNELS 3", "CHANNELS 4") + GOOD_TAIL + motion(["0 0 0"]),
                      "says 4 channels but lists 3", 5),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_input_names_file_line_and_problem(case, tmp_path):
    content, problem, line = BAD_FILES[case]
    path = tmp_path / f"{case.replace(' ', '_')}.bvh"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(CourtsideError) as info:
        read_bvh(path)
    err = info.value
    assert problem in err.problem
    assert err.path == str(path) and str(path) in str(err)
    assert err.line == line


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(CourtsideError, match="cannot read file"):
        read_bvh(tmp_path / "nope.bvh")


def test_latin1_names_are_read():
    text = (GOOD_HEAD.replace("Hips", "H\xfcfte") + GOOD_TAIL + motion(["0 0 0"])).encode("latin-1")
    assert parse_bvh(text, "x.bvh").names == ["H\xfcfte"]


def test_rotation_only_two_axes_and_no_channels_joint():
    text = ("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 5 Xposition Yposition Zposition Zrotation Xrotation\n"
            "JOINT fixed\n{\nOFFSET 0 1 0\nCHANNELS 0\nEnd Site\n{\nOFFSET 0 1 0\n}\n}\n}\n"
            + motion(["0 0 0 90 0"]))
    clip = clip_from_bvh(parse_bvh(text, "two.bvh"), unit_scale=1.0)
    # Rz(90) turns the child's +Y offset to -X (file axes) -> Blender (-1, 0, 0) + nothing else.
    np.testing.assert_allclose(clip.world_positions()[0, 1], [-1, 0, 0], atol=1e-12)
    assert math.isclose(clip.fps, 30.0, rel_tol=1e-3)
