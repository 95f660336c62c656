"""The whole analysis on CMU 06_02: hand and ball phases advance at the dribble frequency."""
import numpy as np
import pytest

from addon.core.analysis import analyze_clip
from addon.core.contacts import CONTACT_BONES, intervals
from addon.core.errors import CourtsideError
from addon.core.library import load_clip


@pytest.fixture(scope="module")
def analysis(cmu):
    return analyze_clip(load_clip(cmu / "06_02.bvh"))


def event_frequency(mask: np.ndarray, fps: float) -> float:
    """Cycles per second counted from contact onsets: (onsets - 1) / time between first and last.
    A contact already on at the first frame is no event (the clip starts with the ball in hand)."""
    onsets = [s for s, _ in intervals(mask) if s > 0]
    return (len(onsets) - 1) / ((onsets[-1] - onsets[0]) / fps)


def phase_frequency(analysis, bone: str, lo: int, hi: int) -> float:
    """Cycles per second of the fitted phase: unwrapped phase advance over [lo, hi]."""
    k = CONTACT_BONES.index(bone)
    vec = analysis.phases.vectors[lo:hi + 1, k]
    angle = np.unwrap(np.arctan2(vec[:, 0], vec[:, 1])) / (2 * np.pi)
    return (angle[-1] - angle[0]) / ((hi - lo) / analysis.clip.fps)


@pytest.mark.parametrize("bone", ["right_hand", "ball"])
def test_hand_and_ball_phases_run_at_the_dribble_frequency(analysis, bone):
    k = CONTACT_BONES.index(bone)
    mask = analysis.contacts[:, k]
    onsets = [s for s, _ in intervals(mask) if s > 0]
    assert len(onsets) >= 4
    expected = event_frequency(mask, analysis.clip.fps)
    measured = phase_frequency(analysis, bone, onsets[0], onsets[-1])
    assert measured == pytest.approx(expected, rel=0.05), (measured, expected)


@pytest.mark.parametrize("bone", ["left_foot", "right_foot"])
def test_foot_phases_run_at_the_step_frequency(analysis, bone):
    k = CONTACT_BONES.index(bone)
    mask = analysis.contacts[:, k]
    moving = np.flatnonzero(analysis.label_values[:, 1] > 0.5)  # the walking part, not the stand
    onsets = [s for s, _ in intervals(mask) if moving[0] <= s <= moving[-1]]
    assert len(onsets) >= 3  # at least two whole strides
    expected = (len(onsets) - 1) / ((onsets[-1] - onsets[0]) / analysis.clip.fps)
    measured = phase_frequency(analysis, bone, onsets[0], onsets[-1])
    assert measured == pytest.approx(expected, rel=0.05), (measured, expected)


def test_the_idle_hand_has_no_phase(analysis):
    k = CONTACT_BONES.index("left_hand")
    assert not analysis.contacts[:, k].any() and np.all(analysis.phases.amplitude[:, k] == 0)
    assert any("left_hand" in n for n in analysis.notes)


def test_short_clip_keeps_ball_contacts_and_labels_and_reports_phases_missing(cmu):
    from addon.core.analysis import sidecar_with_analysis
    from addon.core.contacts import ContactSettings

    clip = load_clip(cmu / "06_02.bvh").with_frames(np.arange(200, 240))  # 0.33 s at 120 fps
    short = analyze_clip(clip)
    assert short.phases is None and "at least" in short.phases_missing
    assert short.phases_missing in short.notes
    assert short.contacts.shape == (40, 5) and short.auto_label_values.shape == (40, 5)
    assert short.ball is not None and np.isfinite(short.ball).all(axis=1).any()
    sidecar = sidecar_with_analysis({}, short, ContactSettings())
    assert sidecar["phases"]["missing"] == short.phases_missing


def test_one_frame_clip_is_a_clear_error(cmu):
    clip = load_clip(cmu / "06_02.bvh")
    with pytest.raises(CourtsideError, match="too short.*at least 2"):
        analyze_clip(clip.with_frames(np.arange(1)))


def test_nan_in_a_ball_track_is_a_clear_error(cmu, tmp_path):
    from addon.core.sidecar import write_sidecar

    mocap = tmp_path / "06_02.bvh"
    mocap.write_bytes((cmu / "06_02.bvh").read_bytes())
    rows = ["frame,x,y,z"] + [f"{f},0.3,0,{'' if 100 <= f < 120 else 1.0}" for f in range(722)]
    (tmp_path / "ball.csv").write_text("\n".join(rows) + "\n")
    write_sidecar(tmp_path / "06_02.courtside.json", {"ball": {"source": "file", "file": "ball.csv"}})
    before = (tmp_path / "06_02.courtside.json").read_bytes()
    with pytest.raises(CourtsideError, match=r"NaN\) at frames 9[0-9]-1[01][0-9]"):
        analyze_clip(load_clip(mocap))
    assert (tmp_path / "06_02.courtside.json").read_bytes() == before
