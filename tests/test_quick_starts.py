"""Quick starts (training option): a clip's starts from standing played faster, against analytic
cases and scipy's quadrature, and the dataset rows they give on a CMU clip."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from addon.core.evaluation import metrics
from addon.core.retime import (QUICK_START_LEAD_S, quick_start_rate, quick_start_times, start_spans)
from training.dataset import DatasetSettings, build_dataset, settings_record

FPS = 120.0
TOP = 1.5  # m/s


def ramp_speed():
    """1 s standing, a linear rise to TOP over 1 s, 1 s at TOP (120 Hz)."""
    t = np.arange(int(3 * FPS)) / FPS
    return t, np.clip(t - 1.0, 0.0, 1.0) * TOP


def test_rate_follows_the_speed_through_a_start_and_is_one_elsewhere():
    t, speed = ramp_speed()
    rate = quick_start_rate(speed, FPS, 2.0)
    [(begin, top, top_speed)] = start_spans(speed, FPS)
    assert speed[begin] < 0.15 <= speed[begin + 1] and top_speed == pytest.approx(TOP)
    span = np.arange(begin, top + 1)
    np.testing.assert_allclose(rate[span], 2.0 - speed[span] / TOP, atol=1e-12)  # 1 + (2 - 1)(1 - v / top)
    lead = int(round(QUICK_START_LEAD_S * FPS))
    assert (rate[:begin - lead] == 1.0).all() and (rate[top + 1:] == 1.0).all()
    fade = rate[begin - lead:begin]
    assert (np.diff(fade) > 0).all() and 1.0 < fade[0] < fade[-1] < 2.0
    np.testing.assert_array_equal(quick_start_rate(speed, FPS, 1.0), 1.0)
    with pytest.raises(ValueError):
        quick_start_rate(speed, FPS, 2.5)


def test_all_ones_is_the_plain_resampling():
    np.testing.assert_allclose(quick_start_times(np.ones(481), FPS, 30.0, shift=1), np.arange(1, 481, 4))


def test_a_faster_start_saves_the_time_the_rate_says_and_does_not_overshoot():
    t, speed = ramp_speed()
    rate = quick_start_rate(speed, FPS, 2.0)
    times = quick_start_times(rate, FPS, 30.0)
    # Output time per source time is 1 / rate: the clip gets shorter by the integral of 1 - 1 / rate.
    saved, _ = quad(lambda s: 1.0 - 1.0 / np.interp(s * FPS, np.arange(len(rate)), rate), 0.0, t[-1], limit=400)
    played = (len(times) - 1) / 30.0 + (t[-1] - times[-1] / FPS)  # output length + the source left over
    assert played == pytest.approx(t[-1] - saved, abs=0.02)  # Euler steps of 1/30 s
    position = np.cumsum(speed) / FPS
    new_speed = np.gradient(np.interp(times, np.arange(len(position)), position)) * 30.0
    assert new_speed.max() <= TOP * 1.025  # never faster than the start's top (but for the 1st-order step)
    [before] = metrics.start_rises(speed, FPS)
    [after] = metrics.start_rises(new_speed, 30.0)
    assert before == pytest.approx(0.8, abs=0.02) and 0.3 < after < 0.6


@pytest.fixture(scope="module")
def datasets(cmu):
    """06_02 (a start from standing into a forward dribble), as captured and with quick starts."""
    paths = [str(cmu / "06_02.bvh")]
    return [build_dataset(DatasetSettings(paths=paths, quick_starts=q)) for q in (1.0, 2.0)]


def test_quick_starts_make_the_clips_start_faster_in_the_rows(datasets):
    rises = []
    for layout, arrays, meta in datasets:
        velocity = arrays["Y"][:, layout.output("root")][:, 3:5]
        lo, hi = meta["variants"][0]["rows"]  # as captured, shift 0
        rises.append(metrics.start_rises(np.linalg.norm(velocity[lo:hi], axis=1), 30.0))
        assert np.isfinite(arrays["X"]).all() and np.isfinite(arrays["Y"]).all()
    (plain,), (quick,) = rises
    assert quick < 0.75 * plain
    assert len(datasets[1][1]["X"]) < len(datasets[0][1]["X"])  # the starts take fewer frames


def test_the_option_off_keeps_the_recorded_settings_and_hash():
    assert "quick_starts" not in settings_record(DatasetSettings())
    assert settings_record(DatasetSettings(quick_starts=1.5))["quick_starts"] == 1.5
