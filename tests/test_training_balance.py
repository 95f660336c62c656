"""Balanced drawing of the training sequences (training/balance.py): counted on constructed inputs."""
from __future__ import annotations

import numpy as np
import pytest

from addon.core.features import CONTROL_FIELDS, CONTROL_PER_KEY, KEYS, FeatureLayout, field_slice
from addon.core.labels import LABELS
from training.balance import balanced_sequences, kind_shares, rare_kinds, sequence_repeats
from training.config import TrainConfig
from training.data import save_dataset
from training.train import train

from test_training import TINY, synthetic


def _columns(layout, key, name):
    start = layout.input("control").start + key * CONTROL_PER_KEY
    part = field_slice(CONTROL_FIELDS, name)
    return slice(start + part.start, start + part.stop)


def _constructed(frames=400):
    """Raw inputs whose current key says 'dribble' everywhere, 'shoot' in frames 100-109, and whose
    trajectory turns 120 degrees a second ahead in frames 300-303 (30 degrees elsewhere)."""
    layout = FeatureLayout(("bone0", "bone1"))
    X = np.zeros((frames, layout.input_size), dtype=np.float32)
    now, last = KEYS // 2, KEYS - 1
    actions = X[:, _columns(layout, now, "actions")]
    actions[:, LABELS.index("dribble")] = 1.0
    actions[100:110, LABELS.index("shoot")] = 0.9
    X[:, _columns(layout, now, "actions")] = actions
    X[:, _columns(layout, now, "direction")] = [1.0, 0.0]
    ahead = np.tile([np.cos(np.radians(30)), np.sin(np.radians(30))], (frames, 1))
    ahead[300:304] = [np.cos(np.radians(-120)), np.sin(np.radians(-120))]
    X[:, _columns(layout, last, "direction")] = ahead
    sequences = np.array([np.arange(s, s + 8) for s in range(frames - 7)])
    return X, sequences, layout


def test_rare_kinds_are_the_sequences_that_touch_a_label_or_a_sharp_turn():
    X, sequences, layout = _constructed()
    kinds = rare_kinds(X, sequences, layout)
    starts = sequences[:, 0]
    # a sequence of 8 frames touches frames 100-109 when it starts at 93..109: 17 sequences
    assert np.array_equal(np.flatnonzero(kinds["shoot"]), np.arange(93, 110))
    assert np.array_equal(np.flatnonzero(kinds["sharp_turn"]), np.arange(293, 304))  # -120 deg counts, 30 does not
    assert kinds["dribble"].all() and not kinds["stand"].any()
    assert len(starts) == 393


def test_repeats_bring_each_rare_kind_to_about_the_share():
    X, sequences, layout = _constructed()
    kinds = rare_kinds(X, sequences, layout)
    repeats = sequence_repeats(kinds, 0.2)
    # shoot 17 / 393 = 4.3 % -> round(0.2 / 0.0433) = 5; the turn 11 / 393 = 2.8 % -> 7; the rest once
    assert set(repeats[kinds["shoot"]]) == {5} and set(repeats[kinds["sharp_turn"]]) == {7}
    assert (repeats[~(kinds["shoot"] | kinds["sharp_turn"])] == 1).all()
    drawn = balanced_sequences(X, sequences, layout, 0.2)
    assert len(drawn) == 393 + 17 * 4 + 11 * 6
    shares = kind_shares(X, drawn, layout)
    assert shares["shoot"] == pytest.approx(85 / 527) and shares["sharp_turn"] == pytest.approx(77 / 527)
    # a kind already common, and a share of 0, change nothing; the cap holds
    assert (sequence_repeats(kinds, 0.0) == 1).all()
    assert sequence_repeats(kinds, 0.5, max_repeat=3).max() == 3
    assert balanced_sequences(X, sequences, layout, 0.0) is sequences


def test_a_balanced_run_draws_more_steps_and_the_setting_is_checked(tmp_path):
    X, G, Y, sequences, validation, layout, meta = synthetic()
    shoot = _columns(layout, KEYS // 2, "actions").start + LABELS.index("shoot")
    X[:, shoot] = -1.0
    X[40:48, shoot] = 1.0  # one short shot in the first (training) clip
    save_dataset(tmp_path / "d.npz", X, G, Y, sequences, validation, layout, meta)
    config = TrainConfig(dataset=str(tmp_path / "d.npz"), out=str(tmp_path / "run"), epochs=1, control_epochs=0,
                         balance_share=0.1, **TINY)
    result = train(config)
    # 429 training sequences, 15 touch the shot (3.5 %): drawn round(0.1 / 0.035) = 3 times
    assert result["step"] == (429 + 15 * 2) // 32
    assert TrainConfig(dataset="d", balance_share=0.7).problems() == ["balance_share must be in [0, 0.5]"]
