"""Joint-position mocap (npz, CSV, JSON) -> Clip: forward kinematics gives the positions back."""
import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from addon.core import quat
from addon.core.errors import CourtsideError
from addon.core.library import find_mocap, load_clip
from addon.core.positions import (JointPositions, _best_rotation, _swing, clip_from_positions, position_error,
                                  read_positions)
from addon.core.roles import detect_roles, missing_roles
from addon.core.skeleton import Skeleton, forward_kinematics
from addon.core.units import leg_chains, standing_height

REPO = Path(__file__).resolve().parents[1]
BALLPLAY = REPO.parent / "shared" / "data" / "ballplay"
RUN_CLIP = "run__013_018pickle_run_3.npz"  # 81 frames: long enough for the phase fit

# A small human: (name, parent, rest offset in metres). Z up, left at +X; the wrist has three
# children (a plane: the twist comes from them), `lhand` sits on its parent (a zero-length bone).
HUMAN = [
    ("Pelvis", None, (0, 0, 0.95)),
    ("L_Hip", "Pelvis", (0.09, 0, -0.05)), ("L_Knee", "L_Hip", (0, 0.01, -0.42)), ("L_Ankle", "L_Knee", (0, -0.01, -0.41)),
    ("L_Toe", "L_Ankle", (0, -0.13, -0.06)),
    ("R_Hip", "Pelvis", (-0.09, 0, -0.05)), ("R_Knee", "R_Hip", (0, 0.01, -0.42)), ("R_Ankle", "R_Knee", (0, -0.01, -0.41)),
    ("R_Toe", "R_Ankle", (0, -0.13, -0.06)),
    ("Spine1", "Pelvis", (0, 0.01, 0.12)), ("Chest", "Spine1", (0, 0, 0.25)), ("Neck", "Chest", (0, 0, 0.2)),
    ("Head", "Neck", (0, -0.02, 0.12)),
    ("L_Shoulder", "Chest", (0.18, 0, 0.15)), ("L_Elbow", "L_Shoulder", (0.28, 0, 0)), ("L_Wrist", "L_Elbow", (0.25, 0, 0)),
    ("L_Index1", "L_Wrist", (0.09, -0.03, 0)), ("L_Pinky1", "L_Wrist", (0.08, 0.03, 0)), ("lhand", "L_Wrist", (0, 0, 0)),
    ("R_Shoulder", "Chest", (-0.18, 0, 0.15)), ("R_Elbow", "R_Shoulder", (-0.28, 0, 0)), ("R_Wrist", "R_Elbow", (-0.25, 0, 0)),
    ("R_Index1", "R_Wrist", (-0.09, -0.03, 0)), ("R_Pinky1", "R_Wrist", (-0.08, 0.03, 0)),
]


def human_positions(frames=40, seed=0):
    """(skeleton, world positions (F, J, 3), world rotations (F, J, 4)): random joint turns up to
    ~40 degrees, the root walking along Y and turning; the reference is core's forward kinematics."""
    names = [n for n, _, _ in HUMAN]
    parents = [names.index(p) if p else -1 for _, p, _ in HUMAN]
    skeleton = Skeleton(names, parents, [o for _, _, o in HUMAN])
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(frames, len(names), 3))
    angles = 0.7 * np.sin(np.linspace(0, 3, frames))[:, None] * rng.uniform(0.2, 1, len(names))
    rotations = quat.from_axis_angle(axes / np.linalg.norm(axes, axis=-1, keepdims=True), angles)
    rotations[:, 0] = quat.from_axis_angle(np.array([0.0, 0, 1]), np.linspace(0, 2.5, frames))
    translations = np.broadcast_to(skeleton.offsets, (frames, len(names), 3)).copy()
    translations[:, 0, 1] += np.linspace(0, 3, frames)
    g_rot, world = forward_kinematics(skeleton.parents, rotations, translations)
    return skeleton, world, g_rot


def positions_of(skeleton, world, fps=60.0, ball=None, path="human.npz"):
    return JointPositions(path=path, names=skeleton.names, parents=skeleton.parents, positions=world, fps=fps, ball=ball)


# -- the maths against independent references ------------------------------------------------------

def test_best_rotation_and_swing_match_scipy():
    rng = np.random.default_rng(3)
    rest = rng.normal(size=(4, 3))
    truth = Rotation.random(20, random_state=4)
    target = np.stack([truth[i].apply(rest) for i in range(20)]) + rng.normal(scale=0.05, size=(20, 4, 3))
    ours = Rotation.from_quat(np.roll(_best_rotation(rest, target), -1, axis=-1))
    for i in range(20):
        reference, _ = Rotation.align_vectors(target[i], rest)
        assert (ours[i] * reference.inv()).magnitude() < 1e-8
    a, b = np.array([0.2, -0.5, 0.8]), rng.normal(size=(20, 3))
    swing = Rotation.from_quat(np.roll(_swing(a, b), -1, axis=-1))
    for i in range(20):
        reference, _ = Rotation.align_vectors(b[i:i + 1], a[None])  # one pair: scipy's shortest arc
        assert (swing[i] * reference.inv()).magnitude() < 1e-8
    flipped = _swing(a, -a[None])  # half a turn, across the bone
    assert np.allclose(quat.rotate(flipped, a), -a)


def test_fk_round_trip_on_an_analytic_skeleton():
    skeleton, world, truth_rot = human_positions()
    clip = clip_from_positions(positions_of(skeleton, world))
    assert position_error(clip, world).max() < 1e-9
    lengths = np.linalg.norm(clip.skeleton.offsets[1:], axis=-1)
    assert np.allclose(lengths, np.linalg.norm(skeleton.offsets[1:], axis=-1), atol=1e-12)
    # One child: the smallest turn in the parent's frame, so the turn's axis lies across the rest bone.
    for joint, child in (("L_Hip", "L_Knee"), ("L_Elbow", "L_Wrist"), ("Neck", "Head")):
        q = clip.rotations[:, clip.skeleton.index(joint)]
        bone = clip.skeleton.offsets[clip.skeleton.index(child)]
        assert np.abs(q[:, 1:] @ bone).max() < 1e-9
    # Several children in a plane (the wrist): the twist follows them; the world rotation is the source's.
    g_rot = clip.world()[0]
    wrist = skeleton.index("L_Wrist")
    turn = quat.multiply(quat.conjugate(truth_rot[:, wrist]), g_rot[:, wrist])  # constant: the rest turn
    assert np.allclose(np.abs(np.sum(turn * turn[:1], axis=-1)), 1.0, atol=1e-9)
    assert clip.unit_name == "m" and clip.fps == 60.0 and clip.ball is None and clip.ball_source == "none"
    assert missing_roles(detect_roles(clip.skeleton)) == []


def test_rest_pose_stands_upright_facing_like_cmu():
    skeleton, world, _ = human_positions()
    clip = clip_from_positions(positions_of(skeleton, world))
    rest = clip.skeleton.rest_positions()
    index = clip.skeleton.index
    lateral = rest[index("L_Hip")] - rest[index("R_Hip")]
    assert lateral[0] > 0.17 and abs(lateral[1]) < 1e-9  # the body's left on +X
    assert rest[index("Head")][2] > rest[index("Pelvis")][2] > rest[index("L_Ankle")][2]
    # The tallest frame is near the generator's own rest (frame 0, no joint turned): about its height.
    assert clip.height() == pytest.approx(standing_height(skeleton, 2, leg_chains(detect_roles(skeleton))), abs=0.01)


def test_y_up_millimetres_are_detected():
    skeleton, world, _ = human_positions()
    y_up = np.stack([world[..., 0], world[..., 2], -world[..., 1]], axis=-1) * 1000.0
    ball = world[:, skeleton.index("L_Wrist")] + 0.12
    y_ball = np.stack([ball[:, 0], ball[:, 2], -ball[:, 1]], axis=-1) * 1000.0
    clip = clip_from_positions(positions_of(skeleton, y_up, ball=y_ball))
    assert clip.unit_name == "mm" and clip.unit_scale == pytest.approx(0.001)
    assert position_error(clip, world).max() < 1e-9
    assert np.allclose(clip.ball, ball) and clip.ball_source == "file:human.npz"


def test_bone_lengths_that_vary_take_the_median():
    skeleton, world, _ = human_positions()
    rng = np.random.default_rng(5)
    noisy = world + rng.normal(scale=0.004, size=world.shape)  # markerless-like jitter, 4 mm
    clip = clip_from_positions(positions_of(skeleton, noisy))
    measured = np.linalg.norm(noisy[:, 1:] - noisy[:, skeleton.parents[1:]], axis=-1)
    long_bones = np.median(measured, axis=0) > 0.05
    rest = np.linalg.norm(clip.skeleton.offsets[1:], axis=-1)
    assert np.allclose(rest[long_bones], np.median(measured, axis=0)[long_bones], atol=1e-12)
    error = position_error(clip, noisy)
    assert error.max() < 0.05 and np.median(error) < 0.02  # each bone aimed from its FK start: no drift


def test_every_ballplay_clip_round_trips():
    files = sorted(BALLPLAY.glob("*.npz"))
    assert len(files) >= 51, f"ballplay clips missing in {BALLPLAY}"
    worst = 0.0
    for path in files:
        data = read_positions(path)
        clip = clip_from_positions(data)
        error = position_error(clip, data.positions)
        worst = max(worst, float(error.max()))
        assert error.max() < 1e-4, (path.name, clip.skeleton.names[int(np.argmax(error))], error.max())
        with np.load(path, allow_pickle=False) as raw:
            assert np.array_equal(clip.ball, raw["ball"].astype(np.float64)) and clip.fps == float(raw["fps"])
            assert np.array_equal(data.contact, raw["contact"])
            measured = np.linalg.norm(raw["positions"][:, 1:] - raw["positions"][:, raw["parents"][1:]], axis=-1)
        assert np.abs(np.linalg.norm(clip.skeleton.offsets[1:], axis=-1) - np.median(measured, axis=0)).max() < 1e-6
        assert clip.unit_name == "m" and 1.45 < clip.height() < 1.75
    assert worst < 2e-6  # measured: 7e-7 m (float32 positions, rigid bones)


def test_load_clip_takes_npz_and_ignores_the_ball_when_the_sidecar_says_none(tmp_path):
    clip = load_clip(BALLPLAY / RUN_CLIP, use_sidecar=False)
    assert clip.frames == 81 and clip.tpose_frame is None and clip.ball_source.startswith("file:")
    assert clip.roles["left_hand"] == "L_Wrist" and len(clip.mirror_pairs) == 23
    no_ball = load_clip(BALLPLAY / RUN_CLIP, sidecar={"ball": {"source": "none"}})
    assert no_ball.ball is None and no_ball.ball_source == "none"


# -- CSV and JSON -----------------------------------------------------------------------------------

def write_csv(path, data: JointPositions, time_column=False, ball=True):
    """The documented CSV layout, written with the csv module as a user's script would."""
    with open(path, "w", newline="") as f:
        if not time_column:
            f.write(f"# fps: {data.fps!r}\n")
        out = csv.writer(f)
        names = list(data.names)
        with_ball = ball and data.ball is not None
        out.writerow(["time" if time_column else "frame"] + [f"{n}.{a}" for n in names for a in "xyz"]
                     + (["ball.x", "ball.y", "ball.z"] if with_ball else []))
        out.writerow(["parent"] + [c for j in data.parents for c in (names[j] if j >= 0 else "", "", "")]
                     + (["", "", ""] if with_ball else []))
        for k, frame in enumerate(data.positions):
            ball_cells = ["" if np.isnan(v) else repr(float(v)) for v in data.ball[k]] if with_ball else []
            out.writerow([repr(k / data.fps) if time_column else k] + [repr(float(v)) for v in frame.ravel()]
                         + ball_cells)


def write_json(path, data: JointPositions, order=None):
    names = list(data.names)
    order = order or list(range(len(names)))
    ball = None if data.ball is None else [None if np.isnan(p).any() else p.tolist() for p in data.ball]
    doc = {"fps": data.fps,
           "joints": [{"name": names[j], "parent": names[data.parents[j]] if data.parents[j] >= 0 else None}
                      for j in order],
           "frames": data.positions[:, order].tolist(), **({"ball": ball} if ball else {})}
    Path(path).write_text(json.dumps(doc))


def test_csv_and_json_round_trip(tmp_path):
    data = read_positions(BALLPLAY / RUN_CLIP)
    data.ball[3:5] = np.nan  # unknown ball samples survive as NaN
    for name, write in (("frames.csv", write_csv), ("times.csv", lambda p, d: write_csv(p, d, time_column=True)),
                        ("clip.json", write_json)):
        write(tmp_path / name, data)
        back = read_positions(tmp_path / name)
        assert back.names == data.names and np.array_equal(back.parents, data.parents), name
        assert np.array_equal(back.positions, data.positions), name
        assert back.fps == pytest.approx(60.0, rel=1e-9) and np.array_equal(np.isnan(back.ball), np.isnan(data.ball))
        assert np.allclose(back.ball, data.ball, equal_nan=True), name
    # JSON joints in any order: read back with parents first, the same clip.
    reverse = list(range(len(data.names)))[::-1]
    write_json(tmp_path / "reversed.json", data, order=reverse)
    back = read_positions(tmp_path / "reversed.json")
    assert back.names[0] == "Pelvis" and all(p < j for j, p in enumerate(back.parents))
    world = clip_from_positions(back).world_positions()
    assert np.abs(world[:, [back.names.index(n) for n in data.names]] - data.positions).max() < 1e-4


def test_folders_list_positions_files_but_not_sidecars_tracks_or_models(tmp_path):
    data = read_positions(BALLPLAY / RUN_CLIP)
    np.savez(tmp_path / "clip.npz", positions=data.positions, names=np.array(data.names), parents=data.parents,
             fps=np.float32(60))
    write_csv(tmp_path / "clip2.csv", data)
    write_json(tmp_path / "clip3.json", data)
    (tmp_path / "ball.csv").write_text("frame,x,y,z\n0,0,0,1\n")
    (tmp_path / "ball.json").write_text('{"fps": 60, "positions": [[0, 0, 1]]}')
    (tmp_path / "clip.courtside.json").write_text('{"format": "courtside-sidecar", "version": 1, "frames": 81}')
    np.savez(tmp_path / "model.npz", w0=np.zeros(3))
    found = [p.name for p in find_mocap([tmp_path])]
    assert found == ["clip.npz", "clip2.csv", "clip3.json"]
    worlds = [load_clip(tmp_path / n, use_sidecar=False).world_positions() for n in found]
    assert all(np.abs(w - data.positions).max() < 1e-4 for w in worlds)
    for track in ("ball.csv", "ball.json"):  # given by hand: a clear error
        with pytest.raises(CourtsideError, match="is a ball track") as info:
            load_clip(tmp_path / track, use_sidecar=False)
        assert info.value.path == str(tmp_path / track)


# -- bad input ----------------------------------------------------------------------------------------

def _npz(path, **changes):
    skeleton, world, _ = human_positions(frames=12)
    arrays = {"positions": world, "names": np.array(skeleton.names), "parents": skeleton.parents, "fps": np.float64(60),
              "ball": world[:, 0] + 1.0}
    arrays.update(changes)
    np.savez(path, **{k: v for k, v in arrays.items() if v is not None})
    return path


def _nan_rows():
    world = human_positions(frames=12)[1].copy()
    world[3:5, 2] = np.nan
    world[9, 7, 1] = np.inf
    return world


BAD_NPZ = {
    "no parents": ({"parents": None}, "has no parents array"),
    "nan rows": ({"positions": _nan_rows()}, r"missing \(NaN or infinite\) at frames 3-4, 9 \(joints L_Knee, R_Ankle\)"),
    "names short": ({"names": np.array([n for n, _, _ in HUMAN][:-1])}, "24 joints in positions, 23 names, 24 parents"),
    "parents short": ({"parents": np.arange(-1, 22)}, "24 joints in positions, 24 names, 23 parents"),
    "ball short": ({"ball": np.zeros((11, 3))}, r"ball has shape \(11, 3\), the positions have 12 frames"),
    "contact long": ({"contact": np.zeros(13)}, r"contact has shape \(13,\)"),
    "child first": ({"parents": np.array([-1, 2, 0] + list(range(2, 23)))}, "'L_Hip' comes before its parent 'L_Knee'"),
    "cycle": ({"parents": np.array([-1, 2, 1] + list(range(2, 23)))}, "cycle through joint 'L_Hip'"),
    "parent out of range": ({"parents": np.array([-1, 40] + list(range(1, 23)))}, "parent index 40, outside 0..23"),
    "nan fps": ({"fps": np.float64(np.nan)}, "fps must be a finite number"),
    "fps array": ({"fps": np.array([60.0, 30.0])}, "fps must be one number"),
    "names numbers": ({"names": np.arange(24)}, "names must be a 1-D array of strings"),
    "duplicate names": ({"names": np.array(["Pelvis"] * 24)}, "names must be non-empty and unique"),
    "stretchy bone": ({"positions": None}, None),  # filled in below
}


@pytest.mark.parametrize("case", sorted(BAD_NPZ))
def test_bad_npz_names_the_file_and_the_problem(tmp_path, case):
    changes, message = BAD_NPZ[case]
    if case == "stretchy bone":
        world = human_positions(frames=12)[1].copy()
        shin = world[:, 3] - world[:, 2]
        world[4:7, 3:5] += 0.6 * (shin / np.linalg.norm(shin, axis=-1, keepdims=True))[4:7, None]  # 3 frames' jump
        changes, message = {"positions": world}, r"bone L_Knee -> L_Ankle changes length from 0.41 to 1.01 \(median 0.41\)"
    path = _npz(tmp_path / "bad.npz", **changes)
    with pytest.raises(CourtsideError, match=message) as info:
        clip_from_positions(read_positions(path))
    assert info.value.path == str(path)


def test_npz_that_is_not_an_archive_of_plain_arrays(tmp_path):
    npy = tmp_path / "bare.npz"
    with open(npy, "wb") as f:
        np.save(f, np.zeros((3, 2, 3)))
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, positions=np.zeros((2, 1, 3)), names=np.array([{"a": 1}], dtype=object), parents=np.array([-1]),
             fps=np.float64(60))
    text = tmp_path / "text.npz"
    text.write_text("frame,x\n")
    for path, message in ((npy, "single .npy array renamed .npz"), (pickled, r"pickled \(object\) arrays"),
                          (text, "is not an npz archive")):
        with pytest.raises(CourtsideError, match=message) as info:
            read_positions(path)
        assert info.value.path == str(path)


def test_bad_csv_and_json(tmp_path):
    data = read_positions(_npz(tmp_path / "good.npz"))
    write_csv(tmp_path / "good.csv", data, ball=False)
    lines = (tmp_path / "good.csv").read_text().splitlines()
    header = lines[1].split(",")
    cases = {}
    cases["no_z.csv"] = "\n".join([lines[0], ",".join(header[:-1]), *[",".join(r.split(",")[:-1]) for r in lines[2:]]])
    cases["unknown_parent.csv"] = "\n".join([lines[0], lines[1], lines[2].replace("Pelvis", "Hips", 1), *lines[3:]])
    cases["no_fps.csv"] = "\n".join(lines[1:])
    cases["nan_row.csv"] = "\n".join([*lines[:5], lines[5].replace(lines[5].split(",")[4], "", 1), *lines[6:]])
    cases["short_row.csv"] = "\n".join([*lines[:4], lines[4].rsplit(",", 1)[0], *lines[5:]])
    cases["skipped_frame.csv"] = "\n".join([*lines[:4], *lines[5:]])
    good = {"fps": 60, "joints": [{"name": "a", "parent": None}, {"name": "b", "parent": "a"}],
            "frames": [[[0, 0, 0], [0, 0, 1]], [[0, 0, 0], [0, 0, 1]]]}
    cases["cycle.json"] = json.dumps({**good, "joints": [{"name": "a", "parent": "b"}, {"name": "b", "parent": "a"}]})
    cases["unknown.json"] = json.dumps({**good, "joints": [{"name": "a", "parent": None}, {"name": "b", "parent": "c"}]})
    cases["short_frame.json"] = json.dumps({**good, "frames": [[[0, 0, 0], [0, 0, 1]], [[0, 0, 0]]]})
    cases["inf_fps.json"] = json.dumps({**good, "fps": float("inf")})
    cases["text_fps.json"] = json.dumps({**good, "fps": "60"})
    cases["ball_length.json"] = json.dumps({**good, "ball": [[0, 0, 1]]})
    cases["null_frame.json"] = json.dumps({**good, "frames": [[[0, 0, 0], [0, 0, 1]], [[0, 0, None], [0, 0, 1]]]})
    expected = {
        "no_z.csv": "joint 'R_Pinky1' has no .z column", "unknown_parent.csv": r"unknown joint names: 'Hips' \(parent of",
        "no_fps.csv": "needs a '# fps: <rate>' line", "nan_row.csv": "missing .* at frames 2 ",
        "short_row.csv": "expected 73 columns, found 72", "skipped_frame.csv": "count up by one",
        "cycle.json": "the parents form a cycle: a, b", "unknown.json": r"unknown joint names: 'c' \(parent of b\)",
        "short_frame.json": r"frames\[1\] has 1 joints, the file names 2", "inf_fps.json": "fps must be a finite number",
        "text_fps.json": "fps must be a number", "ball_length.json": r"ball has shape \(1, 3\), the positions have 2",
        "null_frame.json": "missing .* at frames 1 ",
    }
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(CourtsideError, match=expected[name]) as info:
            read_positions(tmp_path / name)
        assert info.value.path == str(tmp_path / name), name


# -- the command line -------------------------------------------------------------------------------

def courtside(*args):
    return subprocess.run([sys.executable, "-m", "courtside", *map(str, args)], cwd=REPO, capture_output=True,
                          text=True, timeout=300)


def test_inspect_and_analyze_take_a_positions_file(tmp_path):
    clip = tmp_path / RUN_CLIP
    clip.write_bytes((BALLPLAY / RUN_CLIP).read_bytes())
    result = courtside("inspect", "--json", tmp_path)
    assert result.returncode == 0, result.stderr
    (summary,) = json.loads(result.stdout)
    assert summary["frames"] == 81 and summary["fps"] == 60 and summary["joints"] == 53 and summary["unit"] == "m"
    assert summary["roles"]["left_hand"] == "L_Wrist" and summary["ball_source"] == f"file:{clip}"
    result = courtside("analyze", "--dry-run", clip)
    assert result.returncode == 0, result.stderr
    assert "run__013_018pickle_run_3: 81 frames" in result.stdout and "1 of 1 clips analysed" in result.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == [RUN_CLIP]  # a dry run writes nothing
