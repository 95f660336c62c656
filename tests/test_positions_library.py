"""Joint-position mocap retargeted onto the training skeleton (training/positions_library.py)."""
import shutil
from pathlib import Path

import numpy as np
import pytest

from addon.core.ball import BALL_RADIUS_M
from addon.core.contacts import body_points
from addon.core.errors import CourtsideError
from addon.core.library import load_clip
from addon.core.contacts import FLAG_HAND_REACH_M as HAND_REACH_M, flagged_hands
from training.positions_library import convert

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
SHOT = "shot_style1__005_014pickle_shot_001.npz"


class _Points:
    def __init__(self, palms):
        self.palms = palms


def test_the_flag_goes_to_the_hands_near_the_ball():
    palms = np.array([[[0.5, 0, 1], [-0.5, 0, 1]]] * 3, dtype=float)  # left at +x, right at -x
    ball = np.array([[-0.5 - BALL_RADIUS_M, 0, 1], [0, 0, 1], [0, 0, 1]], dtype=float)
    flag = np.array([True, True, False])
    hands = flagged_hands(_Points(palms), ball, flag)
    # frame 0: only the right palm touches; frame 1: neither within reach -> the nearer (a tie: left);
    # frame 2: no flag, no hand
    assert hands.tolist() == [[False, True], [True, False], [False, False]]
    assert HAND_REACH_M < 0.5 - BALL_RADIUS_M


def test_a_ballplay_clip_on_the_cmu_skeleton_keeps_its_ball_in_the_hands(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    shutil.copy(SHARED / "ballplay" / SHOT, src)
    shutil.copy(SHARED / "cmu" / "06_01.bvh", tmp_path)
    out = tmp_path / "out"
    (written,) = convert([src / SHOT], tmp_path / "06_01.bvh", out, progress=lambda *_: None)
    assert written.parent == out and written.name == "shot_style1_005_014pickle_shot_001.bvh"
    clip = load_clip(written)
    cmu = load_clip(tmp_path / "06_01.bvh")
    assert clip.skeleton.names == cmu.skeleton.names and clip.ball_source == "joint:Ball"
    flag = np.load(src / SHOT)["contact"].astype(bool)
    assert clip.frames == len(flag) and clip.fps == 60
    # the hand IK keeps the ball where it sat on the source's palm: on the CMU palm while flagged
    points = body_points(clip)
    gap = np.linalg.norm(points.palms - clip.ball[:, None], axis=-1).min(axis=1) - BALL_RADIUS_M
    assert np.median(np.abs(gap[flag])) < 0.03
    with pytest.raises(CourtsideError, match="exists"):
        convert([src / SHOT], tmp_path / "06_01.bvh", out, progress=lambda *_: None)
