"""Keyframe reduction under a maximum error, checked against np.interp of the kept keys."""
from __future__ import annotations

import numpy as np
import pytest

from addon.core.keyreduce import reduce_groups, reduce_keys


def max_interp_error(frames, values, kept) -> float:
    """The independent reference: np.interp through the kept keys, per component, at every frame."""
    values = np.asarray(values, dtype=np.float64).reshape(len(frames), -1)
    worst = 0.0
    for c in range(values.shape[1]):
        played = np.interp(frames, frames[kept], values[kept, c])
        worst = max(worst, float(np.abs(played - values[:, c]).max()))
    return worst


def noisy_motion(n=1800, k=4, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 30.0
    base = np.stack([np.sin(t * (1.0 + c) + c) * (0.3 + 0.1 * c) for c in range(k)], axis=1)
    return base + 0.002 * np.cumsum(rng.normal(size=(n, k)), axis=0) / np.sqrt(n)


@pytest.mark.parametrize("max_error", [0.0, 1e-4, 1e-3, 1e-2, 0.1])
def test_every_frame_within_the_bound(max_error):
    frames = np.arange(1, 1801, dtype=np.float64)
    values = noisy_motion()
    kept = reduce_keys(frames, values, max_error)
    assert kept[0] == 0 and kept[-1] == len(frames) - 1
    assert np.all(np.diff(kept) > 0)
    assert max_interp_error(frames, values, kept) <= max_error + 1e-12
    if max_error >= 1e-2:
        assert len(kept) < len(frames) / 2  # a smooth curve loses most keys


def test_a_larger_error_keeps_fewer_keys():
    frames = np.arange(600, dtype=np.float64)
    values = noisy_motion(600, 3, seed=1)
    counts = [len(reduce_keys(frames, values, e)) for e in (1e-5, 1e-4, 1e-3, 1e-2)]
    assert counts == sorted(counts, reverse=True) and counts[0] > counts[-1]


def test_piecewise_linear_reduces_to_exactly_its_corners():
    frames = np.arange(0, 200, dtype=np.float64)
    corners = np.array([0, 17, 40, 41, 90, 150, 199])
    corner_values = np.array([[0.0, 1.0], [2.0, -1.0], [2.5, 3.0], [-1.0, 3.0], [0.25, 0.0], [0.25, 5.0],
                              [1.0, -2.0]])
    values = np.stack([np.interp(frames, corners, corner_values[:, c]) for c in range(2)], axis=1)
    for max_error in (0.0, 1e-9, 1e-3):
        np.testing.assert_array_equal(reduce_keys(frames, values, max_error), corners)


def test_one_component_corner_keeps_the_key_for_the_whole_group():
    frames = np.arange(50, dtype=np.float64)
    values = np.zeros((50, 3))
    values[:, 1] = np.interp(frames, [0, 20, 49], [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(reduce_keys(frames, values, 0.0), [0, 20, 49])


def test_constant_keeps_two_keys():
    frames = np.arange(1, 101, dtype=np.float64)
    np.testing.assert_array_equal(reduce_keys(frames, np.full((100, 4), 0.7071067811865476), 0.0), [0, 99])
    np.testing.assert_array_equal(reduce_keys(frames, np.full(100, -3.0), 1e-3), [0, 99])


def test_error_zero_keeps_what_is_needed():
    frames = np.arange(40, dtype=np.float64)
    rng = np.random.default_rng(3)
    values = rng.normal(size=(40, 2))  # no three keys in a line: every key is needed
    np.testing.assert_array_equal(reduce_keys(frames, values, 0.0), np.arange(40))
    # A line with some noisy keys in it: the noisy ones and their neighbours stay, the line's interior goes.
    line = 0.5 * frames + 1.0
    line[10] += 0.3
    kept = reduce_keys(frames, line, 0.0)
    assert max_interp_error(frames, line, kept) <= 1e-12
    np.testing.assert_array_equal(kept, [0, 9, 10, 11, 39])


def test_uneven_frames_and_tiny_inputs():
    frames = np.array([0.0, 0.5, 3.0, 3.25, 10.0, 11.0])
    values = 2.0 * frames - 1.0
    np.testing.assert_array_equal(reduce_keys(frames, values, 0.0), [0, 5])
    np.testing.assert_array_equal(reduce_keys([1.0], [[2.0, 3.0]], 0.1), [0])
    np.testing.assert_array_equal(reduce_keys([1.0, 2.0], [0.0, 5.0], 0.1), [0, 1])
    assert len(reduce_keys(np.arange(0.0), np.zeros((0, 3)), 0.1)) == 0


def test_bad_input_is_refused():
    with pytest.raises(ValueError):
        reduce_keys([0.0, 1.0, 1.0], [0.0, 1.0, 2.0], 0.1)
    with pytest.raises(ValueError):
        reduce_keys([0.0, 1.0, 2.0], [0.0, np.nan, 2.0], 0.1)
    with pytest.raises(ValueError):
        reduce_keys([0.0, 1.0, 2.0], [0.0, 1.0, 2.0], -1.0)


def test_groups_are_independent_and_match_one_at_a_time():
    frames = np.arange(1, 301, dtype=np.float64)
    groups = [noisy_motion(300, 4, seed=s) for s in range(5)] + [noisy_motion(300, 3, seed=9)]
    groups.append(np.zeros((300, 3)))
    errors = np.array([1e-3, 1e-4, 0.0, 1e-2, 1e-3, 1e-3, 1e-3])
    batched = reduce_groups(frames, groups, errors)
    for g, e, kept in zip(groups, errors, batched):
        np.testing.assert_array_equal(kept, reduce_keys(frames, g, e))
        assert max_interp_error(frames, g, kept) <= e + 1e-12
    assert len(batched[-1]) == 2


def test_a_long_clip_stays_within_the_bound():
    """1,800 frames x 62 groups (31 bones' quaternions and locations). Its speed is measured in
    benchmarks/bench_keyreduce.py, not asserted here."""
    frames = np.arange(1, 1801, dtype=np.float64)
    groups = [noisy_motion(1800, 4 if g % 2 == 0 else 3, seed=g) for g in range(62)]
    kept = reduce_groups(frames, groups, 1e-4)
    assert all(max_interp_error(frames, g, k) <= 1e-4 + 1e-12 for g, k in zip(groups, kept))


def test_stepped_keys_hold_within_the_bound():
    from addon.core.keyreduce import reduce_steps
    contact = np.array([0, 0, 0, 1, 1, 1, 1, 0, 0, 1], dtype=float)
    np.testing.assert_array_equal(reduce_steps(contact, 0.0), [0, 3, 7, 9])
    np.testing.assert_array_equal(reduce_steps(np.zeros(20), 0.0), [0, 19])
    rng = np.random.default_rng(5)
    soft = np.clip(np.cumsum(rng.normal(scale=0.05, size=500)), 0, 1)
    for max_error in (0.0, 0.01, 0.1):
        kept = reduce_steps(soft, max_error)
        held = soft[kept][np.searchsorted(kept, np.arange(500), side="right") - 1]
        assert np.abs(held - soft).max() <= max_error
        assert kept[0] == 0 and kept[-1] == 499
