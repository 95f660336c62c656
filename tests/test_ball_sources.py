"""Ball track sources: a ball joint in the mocap, CSV and JSON track files."""
import json

import numpy as np
import pytest

from addon.core.ball import attach_track_file, read_track_file, split_ball_joint
from addon.core.bvh import parse_bvh
from addon.core.clip import clip_from_bvh
from addon.core.errors import CourtsideError
from addon.core.library import load_clip, prepare_clip
from addon.core.sidecar import write_sidecar

WITH_BALL = (
    "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n"
    "End Site\n{\nOFFSET 0 1 0\n}\n}\n"
    "ROOT Ball\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\nEnd Site\n{\nOFFSET 0 0.24 0\n}\n}\n"
    "MOTION\nFrames: 3\nFrame Time: 0.0333333\n"
    "0 1 0 0.5 0.2 0\n0 1 0 0.5 0.6 0\n0 1 0 0.5 1.0 -0.1\n"
)


def test_ball_joint_becomes_the_track():
    clip = prepare_clip(clip_from_bvh(parse_bvh(WITH_BALL, "b.bvh"), unit_scale=1.0), remove_tpose=False)
    assert clip.ball_source == "joint:Ball" and clip.skeleton.names == ("Hips",)
    np.testing.assert_allclose(clip.ball, [[0.5, 0, 0.2], [0.5, 0, 0.6], [0.5, 0.1, 1.0]], atol=1e-12)


def test_split_unknown_joint_is_an_error():
    clip = clip_from_bvh(parse_bvh(WITH_BALL, "b.bvh"), unit_scale=1.0)
    with pytest.raises(CourtsideError, match="no joint named 'Basket'"):
        split_ball_joint(clip, "Basket")


def test_csv_track_by_frame_through_the_sidecar(tmp_path, cmu):
    mocap = tmp_path / "06_02.bvh"
    mocap.write_bytes((cmu / "06_02.bvh").read_bytes())
    rows = ["frame,x,y,z"] + [f"{f},{0.01 * f},0,1.0" for f in range(0, 722, 2)]
    (tmp_path / "ball.csv").write_text("\n".join(rows) + "\n")
    write_sidecar(tmp_path / "06_02.courtside.json", {"ball": {"source": "file", "file": "ball.csv"}})
    clip = load_clip(mocap)
    assert clip.ball_source.endswith("ball.csv") and clip.ball.shape == (721, 3)
    # Frame numbers count from the file's first frame (the T-pose), which load_clip removes.
    np.testing.assert_allclose(clip.ball[:5, 0], [0.01, 0.02, 0.03, 0.04, 0.05], atol=1e-12)
    assert np.isnan(clip.ball[-1]).all()  # the track ends at frame 720, the clip at 721


def test_json_track_with_gaps(tmp_path, cmu):
    path = tmp_path / "t.json"
    path.write_text(json.dumps({"fps": 30, "positions": [[0, 0, 1], None, [0, 0, 3], [0, 0, 4]]}))
    times, positions, in_frames = read_track_file(path)
    assert not in_frames and np.isnan(positions[1]).all()
    np.testing.assert_allclose(times, [0, 1 / 30, 2 / 30, 0.1])
    clip = attach_track_file(load_clip(cmu / "06_02.bvh", remove_tpose=False), path)
    assert clip.ball[0, 2] == 1.0 and np.isnan(clip.ball[4]).all()  # frame 4 is 1/30 s: unknown


@pytest.mark.parametrize("name,text,problem", [
    ("a.csv", "t,x,y\n0,1,2\n", "needs a header"),
    ("b.csv", "time,x,y,z\n0,1,2,zz\n", "not a number"),
    ("c.json", "{bad", "invalid JSON"),
    ("d.json", '{"positions": [[0,0,0]]}', "positive 'fps'"),
    ("e.json", '{"fps": 30, "positions": [[0,0]]}', "positions[0]"),
])
def test_bad_track_files(tmp_path, name, text, problem):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(CourtsideError, match=problem.replace("[", r"\[").replace("]", r"\]")) as info:
        read_track_file(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("file, problem", [("../../nowhere/ball.csv", "cannot read ball track"),
                                           ("ball.txt", "must be one of")])
def test_a_sidecars_bad_ball_file_names_the_sidecar_and_the_field(tmp_path, cmu, file, problem):
    mocap = tmp_path / "06_02.bvh"
    mocap.write_bytes((cmu / "06_02.bvh").read_bytes())
    side = tmp_path / "06_02.courtside.json"
    write_sidecar(side, {"ball": {"source": "file", "file": file}})
    before = side.read_bytes()
    with pytest.raises(CourtsideError, match=problem) as info:
        load_clip(mocap)
    message = str(info.value)
    assert message.startswith(f"{side}:") and 'field "ball.file"' in message and file.split("/")[-1] in message
    assert side.read_bytes() == before
