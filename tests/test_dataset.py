"""Dataset rows from CMU clips: layout, root frame, mirroring, the split and the sequences."""
import numpy as np
import pytest

from addon.core.features import FeatureLayout
from training.dataset import SEQUENCE_LENGTH, DatasetSettings, build_dataset


@pytest.fixture(scope="module")
def built(cmu):
    settings = DatasetSettings(paths=[str(cmu / n) for n in ("06_02.bvh", "06_06.bvh", "06_08.bvh")],
                               validation_clips=["06_06"])
    return build_dataset(settings)


def test_layout_and_finite_rows(built):
    layout, arrays, meta = built
    assert isinstance(layout, FeatureLayout) and len(layout.posture_bones) == 25
    n = len(arrays["X"])
    assert arrays["X"].shape == (n, layout.input_size) and arrays["G"].shape == (n, layout.gating_size)
    assert arrays["Y"].shape == (n, layout.output_size)
    for key in ("X", "G", "Y"):
        assert np.isfinite(arrays[key]).all(), key
    assert len(meta["variants"]) == 3 * 2 * 2  # clips x (original, mirror) x two frame shifts
    assert [s["file"] for s in meta["sources"]] == ["06_02.bvh", "06_06.bvh", "06_08.bvh"]


def test_split_is_by_clip_and_sequences_stay_inside_variants(built):
    layout, arrays, meta = built
    for v in meta["variants"]:
        lo, hi = v["rows"]
        assert arrays["validation"][lo:hi].all() == (v["clip"] == "06_06")
        assert not arrays["validation"][lo:hi].any() or v["clip"] == "06_06"
    seq = arrays["sequences"]
    assert seq.shape[1] == SEQUENCE_LENGTH and (np.diff(seq, axis=1) == 1).all()
    bounds = np.array([v["rows"] for v in meta["variants"]])
    variant_of = np.searchsorted(bounds[:, 1], seq, side="right")
    assert (variant_of == variant_of[:, :1]).all()  # no sequence crosses two variants


def test_root_frame_velocity_matches_the_motion(built):
    layout, arrays, meta = built
    vel = arrays["Y"][:, layout.output("root")][:, 3:5]
    for v in meta["variants"]:
        lo, hi = v["rows"]
        moving = np.linalg.norm(vel[lo:hi], axis=1) > 0.5
        mean = vel[lo:hi][moving].mean(axis=0)
        if v["clip"] == "06_02":  # forward dribble: along +x (forward)
            assert mean[0] > 1.0 and abs(mean[1]) < 0.3
        elif v["clip"] == "06_06":  # backward dribble
            assert mean[0] < -0.8
        else:  # sideways dribble: along y, and the mirror goes the other way
            assert abs(mean[1]) > 0.8 and abs(mean[0]) < 0.3
            assert np.sign(mean[1]) == (-1 if v["mirrored"] else 1)


def test_mirrored_rows_reflect_the_original(built):
    layout, arrays, meta = built
    rows = {(v["clip"], v["mirrored"], v["shift"]): v["rows"] for v in meta["variants"]}
    (a0, a1), (b0, b1) = rows[("06_02", False, 0)], rows[("06_02", True, 0)]
    pos = arrays["X"][:, layout.input("posture")].reshape(len(arrays["X"]), -1, 12)
    bones = list(layout.posture_bones)
    left, right = bones.index("LeftHand"), bones.index("RightHand")
    original, mirrored = pos[a0:a1, right, :3], pos[b0:b1, left, :3]
    np.testing.assert_allclose(mirrored[:, 0], original[:, 0], atol=1e-5)  # forward stays
    np.testing.assert_allclose(mirrored[:, 1], -original[:, 1], atol=1e-5)  # left becomes right
    np.testing.assert_allclose(mirrored[:, 2], original[:, 2], atol=1e-5)  # height stays


def test_empty_or_unlabelled_library_is_a_clear_error(cmu, tmp_path):
    from addon.core.errors import CourtsideError
    from addon.core.sidecar import write_sidecar

    with pytest.raises(CourtsideError, match="no mocap files"):
        build_dataset(DatasetSettings(paths=[str(tmp_path)]))
    (tmp_path / "06_02.bvh").write_bytes((cmu / "06_02.bvh").read_bytes())
    write_sidecar(tmp_path / "06_02.courtside.json", {"labels": {"edited": True, "segments": []}})
    with pytest.raises(CourtsideError, match="06_02.bvh: clip has no action labels"):
        build_dataset(DatasetSettings(paths=[str(tmp_path)], require_labels=True))


def test_each_sidecar_is_read_once_and_its_decisions_apply(cmu, tmp_path, monkeypatch):
    """One read per clip: the builder passes the sidecar it read to load_clip (whose unit override
    shows in the skeleton) and to the analysis (whose label edits show in the rows)."""
    import addon.core.library as library
    import training.dataset as dataset
    from addon.core.labels import LABELS
    from addon.core.sidecar import read_sidecar, write_sidecar

    (tmp_path / "06_02.bvh").write_bytes((cmu / "06_02.bvh").read_bytes())
    scale = 0.05
    write_sidecar(tmp_path / "06_02.courtside.json",
                  {"unit_scale": scale, "labels": {"edited": True, "segments": [{"label": "hold", "start": 0, "end": 200}]}})
    reads = []

    def counted(path):
        reads.append(str(path))
        return read_sidecar(path)

    monkeypatch.setattr(dataset, "read_sidecar", counted)
    monkeypatch.setattr(library, "read_sidecar", counted)
    layout, arrays, meta = build_dataset(DatasetSettings(paths=[str(tmp_path)], mirror=False, shifts=1))
    assert reads == [str(tmp_path / "06_02.courtside.json")]
    plain = library.load_clip(cmu / "06_02.bvh", use_sidecar=False)
    thigh = plain.skeleton.names.index("LeftUpLeg")
    assert np.allclose(meta["skeleton"]["offsets"][thigh], plain.skeleton.offsets[thigh] / plain.unit_scale * scale,
                       atol=1e-6)
    actions = arrays["Y"][:, layout.output("root")][:, -len(LABELS):]  # the next frame's labels
    assert (actions[:40].argmax(axis=1) == LABELS.index("hold")).all()  # 40 rows at 30 Hz: 160 source frames


def test_a_clip_too_short_for_phases_gives_no_rows_and_the_rest_builds(cmu, tmp_path):
    from test_cli import _first_frames

    library = tmp_path / "library"
    library.mkdir()
    (library / "06_06.bvh").write_bytes((cmu / "06_06.bvh").read_bytes())
    _first_frames(cmu / "06_02.bvh", library / "short.bvh", 56)
    layout, arrays, meta = build_dataset(DatasetSettings(paths=[str(library)], mirror=False, shifts=1))
    assert {v["clip"] for v in meta["variants"]} == {"06_06"}
    assert len(arrays["X"]) > 0 and np.isfinite(arrays["X"]).all()


def test_sequences_inside_a_gap_of_the_ball_track_can_be_left_out(cmu, tmp_path):
    """06_14: the solver loses the ball from the last bounce to the two-hand hold (30 Hz frames
    27-54, known before and after); after the shot it is gone to the clip's end (no gap)."""
    import shutil

    from addon.core.analysis import analyze_clip
    from addon.core.library import load_clip
    from training.dataset import ball_gap_rows

    shutil.copy2(cmu / "06_14.bvh", tmp_path / "06_14.bvh")
    base = dict(paths=[str(tmp_path)], mirror=False, shifts=1)
    _, kept, _ = build_dataset(DatasetSettings(**base))
    _, dropped, _ = build_dataset(DatasetSettings(**base, drop_ball_gaps=True))
    rows = len(kept["X"])
    gap = ball_gap_rows(analyze_clip(load_clip(tmp_path / "06_14.bvh", use_sidecar=False)), 30.0, 0, rows)
    # rows 26-54: frame 27 (the first unknown) is row 26's next frame, frame 54 (the last) row 54's own
    assert np.array_equal(np.flatnonzero(gap), np.arange(26, 55))
    assert len(kept["sequences"]) == rows - SEQUENCE_LENGTH + 1
    # every sequence touching rows 26-54 (starting at 19 .. 54) is left out, the others stay
    starts = dropped["sequences"][:, 0]
    assert np.array_equal(starts, np.setdiff1d(np.arange(rows - SEQUENCE_LENGTH + 1), np.arange(19, 55)))
    np.testing.assert_array_equal(dropped["X"], kept["X"])  # the rows themselves are the same


def test_ball_targets_inside_a_gap_of_the_ball_track_can_be_masked(cmu, tmp_path):
    """06_14's gap (frames 27-54): the rows stay, their next-frame ball, the hands' and the ball's
    contacts and phase updates and the dribble pivot are unknown targets; the posture stays known."""
    import shutil

    shutil.copy2(cmu / "06_14.bvh", tmp_path / "06_14.bvh")
    base = dict(paths=[str(tmp_path)], mirror=False, shifts=1)
    layout, kept, _ = build_dataset(DatasetSettings(**base))
    _, masked, _ = build_dataset(DatasetSettings(**base, mask_ball_gaps=True))
    assert "y_known" not in kept
    known = masked["y_known"]
    np.testing.assert_array_equal(masked["Y"], kept["Y"])
    assert np.array_equal(masked["sequences"], kept["sequences"])
    rows = len(kept["Y"])
    ball = known[:, layout.output("ball")]
    # row t predicts frame t + 1: rows 26-53 have their next frame in the gap
    assert np.array_equal(np.flatnonzero(~ball.all(axis=1)), np.arange(26, 54))
    assert not ball[26:54].any()
    contacts = known[:, layout.output("contacts")]
    feet = [layout.contact_bones.index(b) for b in ("left_foot", "right_foot")]
    hands = [layout.contact_bones.index(b) for b in ("left_hand", "right_hand", "ball")]
    assert contacts[:, feet].all() and not contacts[26:54][:, hands].any() and contacts[:26, hands].all()
    assert known[:, layout.output("posture")].all()
    phases = known[:, layout.output("phase_updates")].reshape(rows, -1, len(layout.contact_bones), 4)
    assert phases[:, :, feet].all()
    assert not phases[30, 0][hands].any() and phases[30, -1][hands].all()  # keys now (in the gap) .. +1 s (not)
    # the pivot reaches 5 frames past the gap (its 0.25 s smoothing), the root's travel not at all
    root = known[:, layout.output("root")]
    pivot = slice(5, 11)  # after delta 2, turn 1, velocity 2: pivot 3, momentum 3
    assert not root[21:59, pivot].any() and root[:21, pivot].all() and root[59:, pivot].all()
    assert root[:, :5].all() and root[:, 11:].all()
