"""The shipped default network: loads for the CMU skeleton, small enough to ship, and predicts."""
import numpy as np

from addon.core.bundle import load_bundle
from addon.core.runtime.network import forward
from pathlib import Path

from training.dataset import DatasetSettings, build_dataset

DEFAULT = Path(__file__).resolve().parents[1] / "presets" / "models" / "default.npz"


def test_default_bundle_ships_and_fits_the_cmu_skeleton(cmu):
    assert DEFAULT.stat().st_size < 10 * 2 ** 20
    from addon.core.library import load_clip

    clip = load_clip(cmu / "06_02.bvh")
    bundle = load_bundle(DEFAULT, expect_skeleton=clip.skeleton.names)
    assert bundle.experts == 8 and bundle.has_control_model
    assert tuple(bundle.metadata["layout"]["posture_bones"]) == tuple(clip.roles["posture"])
    assert bundle.metadata["dataset"]["validation_clips"] == ["06_05", "06_07"]


def test_default_network_predicts_a_held_out_clip_better_than_the_mean(cmu):
    bundle = load_bundle(DEFAULT)
    layout, arrays, _ = build_dataset(DatasetSettings(paths=[str(cmu / "06_05.bvh")], mirror=False, shifts=1,
                                                      validation_fraction=0))
    norm = {k: bundle[f"norm.{k}"] for k in ("x_mean", "x_std", "g_mean", "g_std", "y_mean", "y_std")}
    x = (arrays["X"] - norm["x_mean"]) / norm["x_std"]
    g = (arrays["G"] - norm["g_mean"]) / norm["g_std"]
    y = (arrays["Y"] - norm["y_mean"]) / norm["y_std"]
    pred = forward(bundle, x, g)
    assert np.isfinite(pred).all()
    mse = float(np.mean((pred - y) ** 2))
    baseline = float(np.mean(y ** 2))  # predicting the training mean
    assert mse < 0.5 * baseline, (mse, baseline)
    posture = layout.output("posture")
    assert float(np.mean((pred[:, posture] - y[:, posture]) ** 2)) < 0.3
