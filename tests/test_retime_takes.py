"""Takes resampled to one rate for export, against independent references: scipy's Slerp for the
rotations, np.interp for translations and the ball, the nearest source frame for contacts and labels."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from addon.core.errors import CourtsideError
from addon.core.library import load_clip
from addon.core.retime import common_rate, resample_take
from clip_take import take_from_clip


@pytest.fixture(scope="module")
def take(cmu):
    """06_02 (120 fps) with made-up contacts, labels, phases and a ball with a gap."""
    clip = load_clip(cmu / "06_02.bvh")
    take = take_from_clip(clip).with_frames(slice(0, 241))
    frames = take.frames
    rng = np.random.default_rng(0)
    take.contacts = (rng.random((frames, 5)) > 0.5).astype(np.float32)
    take.labels = rng.random((frames, 5)).astype(np.float32)
    angle = 2 * np.pi * 2.0 * np.arange(frames) / take.fps  # a 2 Hz phase
    amplitude = np.linspace(0.5, 1.0, frames)
    take.phases = np.stack([amplitude * np.sin(angle), amplitude * np.cos(angle)], -1)[:, None, :].repeat(5, 1)
    take.ball = np.cumsum(rng.normal(size=(frames, 3)) * 0.01, axis=0)
    take.ball[100:110] = np.nan
    return take.validate()


def reference(take, fps):
    """Times of the output frames in source frames, scipy Slerp per joint, np.interp per component."""
    count = int(np.floor((take.frames - 1) * fps / take.fps + 1e-6)) + 1
    times = np.arange(count) * take.fps / fps
    source = np.arange(take.frames)
    rotations = np.empty((count, len(take.skeleton), 4))
    for j in range(len(take.skeleton)):
        wxyz = take.rotations[:, j]
        slerp = Slerp(source, Rotation.from_quat(wxyz[:, [1, 2, 3, 0]]))
        rotations[:, j] = slerp(times).as_quat()[:, [3, 0, 1, 2]]
    translations = np.stack([[np.interp(times, source, take.translations[:, j, c]) for c in range(3)]
                             for j in range(len(take.skeleton))], -1).transpose(1, 2, 0)
    return times, rotations, translations


def same_rotation(a, b) -> float:
    return float(np.abs(np.abs(np.sum(a * b, axis=-1)) - 1.0).max())


def test_120_to_30_picks_every_fourth_frame_exactly(take):
    out = resample_take(take, 30.0)
    assert out.fps == 30.0 and out.frames == 61 and out.name == take.name
    np.testing.assert_array_equal(out.rotations, take.rotations[::4])
    np.testing.assert_array_equal(out.translations, take.translations[::4])
    np.testing.assert_array_equal(out.contacts, take.contacts[::4])
    np.testing.assert_array_equal(out.labels, take.labels[::4])
    np.testing.assert_array_equal(out.phases, take.phases[::4])
    np.testing.assert_array_equal(out.ball, take.ball[::4])  # NaN where the source is unknown


@pytest.mark.parametrize("fps", [50.0, 300.0, 24.0])
def test_other_rates_match_scipy_slerp_and_np_interp(take, fps):
    out = resample_take(take, fps)
    times, rotations, translations = reference(take, fps)
    assert out.frames == len(times) and out.duration == pytest.approx(len(times) / fps)
    assert same_rotation(out.rotations, rotations) < 1e-9
    np.testing.assert_allclose(out.translations, translations, atol=1e-12)
    nearest = np.rint(times).astype(int)
    np.testing.assert_array_equal(out.contacts, take.contacts[nearest])
    np.testing.assert_array_equal(out.labels, take.labels[nearest])
    known = np.isfinite(take.ball).all(axis=1)
    for c in range(3):
        expected = np.interp(times, np.arange(take.frames), take.ball[:, c])
        near_gap = ~(known[np.floor(times).astype(int)] & known[np.minimum(np.ceil(times), take.frames - 1).astype(int)])
        np.testing.assert_allclose(out.ball[~near_gap, c], expected[~near_gap], atol=1e-12)
        assert np.isnan(out.ball[near_gap, c]).all()
    # The phase keeps turning at 2 Hz with its amplitude: angle and length at the output times.
    angle = 2 * np.pi * 2.0 * times / take.fps
    amplitude = np.interp(times, np.arange(take.frames), np.linspace(0.5, 1.0, take.frames))
    np.testing.assert_allclose(out.phases[:, 0, 0], amplitude * np.sin(angle), atol=1e-9)
    np.testing.assert_allclose(out.phases[:, 0, 1], amplitude * np.cos(angle), atol=1e-9)


def test_30_to_120_keeps_the_30_fps_frames_and_the_duration(take):
    low = resample_take(take, 30.0)
    high = resample_take(low, 120.0)
    assert high.frames == (low.frames - 1) * 4 + 1
    np.testing.assert_array_equal(high.rotations[::4], low.rotations)
    np.testing.assert_array_equal(high.translations[::4], low.translations)
    assert (high.frames - 1) / high.fps == pytest.approx((low.frames - 1) / low.fps)


def test_same_rate_is_the_same_take_and_a_bad_rate_is_an_error(take):
    assert resample_take(take, take.fps) is take
    for fps in (0.0, -30.0, float("nan"), float("inf")):
        with pytest.raises(CourtsideError, match="cannot resample take"):
            resample_take(take, fps)


def test_common_rate_resamples_only_when_rates_differ_and_says_so(take):
    low = resample_take(take, 30.0)
    low.name = "synthesis"
    takes, notes = common_rate([low, low], 120.0)
    assert notes == [] and takes[0] is low
    takes, notes = common_rate([take, low], 30.0)
    assert [t.fps for t in takes] == [30.0, 30.0] and takes[1] is low
    assert notes == [f"resampled {take.name} from 120 to 30 fps"]
    takes, notes = common_rate([take, low], mode="highest")
    assert [t.fps for t in takes] == [120.0, 120.0] and notes == ["resampled synthesis from 30 to 120 fps"]
    takes, notes = common_rate([take, low], mode="lowest")
    assert [t.fps for t in takes] == [30.0, 30.0]
