"""Training presets (quick / default / full): what `--preset` gives, what overrides it, and the time
estimate the Blender Train panel shows (tests/test_blender_train_presets.py draws the panel)."""
from __future__ import annotations

import argparse
import json

import pytest

from addon.core.train_presets import PRESETS, describe_estimate, estimate_seconds, rows_for
from training.config import TrainConfig, add_arguments, config_from_args


def parse(*argv) -> TrainConfig:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return config_from_args(parser.parse_args(["d.npz", *argv]))


def test_a_preset_gives_its_settings_and_flags_override_them(tmp_path):
    quick = parse("--preset", "quick")
    assert (quick.experts, quick.hidden, quick.gating_hidden, quick.epochs, quick.control_epochs, quick.float16,
            quick.threads) == (4, (128, 128), (64, 64), 10, 3, True, 1)
    assert parse("--preset", "default").hidden == (256, 256) and parse("--preset", "default").epochs == 30
    full = parse("--preset", "full")
    reference = TrainConfig(dataset="d.npz")
    assert (full.experts, full.hidden, full.epochs) == (reference.experts, reference.hidden, reference.epochs)
    over = parse("--preset", "quick", "--epochs", "3", "--hidden", "64,64", "--no-float16")
    assert (over.epochs, over.hidden, over.experts, over.float16) == (3, (64, 64), 4, False)
    file = tmp_path / "c.json"
    file.write_text(json.dumps({"experts": 6}))
    assert parse("--preset", "quick", "--config", str(file)).experts == 6  # the file over the preset
    assert parse("--preset", "quick", "--config", str(file), "--experts", "2").experts == 2  # flags over both
    assert TrainConfig.from_preset("quick", dataset="d.npz", epochs=1).epochs == 1
    with pytest.raises(ValueError, match="unknown preset"):
        TrainConfig.from_preset("huge")


def test_the_estimate_orders_the_presets_and_quick_fits_ten_minutes_on_the_cmu_clips():
    rows = rows_for(114.0)  # the 16 CMU clips: 114 s of mocap -> ~13,700 rows
    assert 13_000 < rows < 14_500
    times = {name: estimate_seconds(values, rows) for name, values in PRESETS.items()}
    assert times["quick"] < times["default"] < times["full"]
    assert times["quick"] < 600
    assert estimate_seconds(PRESETS["quick"], 2 * rows) > 1.9 * estimate_seconds(PRESETS["quick"], rows,
                                                                                  build_dataset=False)
    # rare motion drawn more often (--balance-share): 1 + 1.6 x share times the motion steps
    motion = estimate_seconds(dict(PRESETS["default"], control_epochs=0), rows, build_dataset=False)
    balanced = estimate_seconds(dict(PRESETS["default"], control_epochs=0, balance_share=0.12), rows,
                                build_dataset=False)
    assert balanced == pytest.approx(motion * 1.192, rel=2e-3)
    assert describe_estimate(45) == "about 45 s" and describe_estimate(600) == "about 10 min"
    assert describe_estimate(4 * 3600) == "about 4.0 h" and describe_estimate(0) == "unknown"
