"""The baseline architectures (mann, pfnn, mlp) beside the default lmp: each trains, exports a bundle
the numpy runtime loads and drives, and the runtime's forward pass equals torch's; the pfnn global
phase and its phase function are as addon/core/runtime/gating.py defines them.

One dataset is built from one CMU clip (06_02) with the real analysis; each architecture then trains
a tiny network for one epoch of a few steps on it.
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from addon.core.bundle import load_bundle, save_bundle
from addon.core.errors import CourtsideError
from addon.core.library import load_clip
from addon.core.runtime import gating as arch
from addon.core.runtime import network
from addon.core.runtime.controller import Controller
from addon.core.runtime.network import Runtime
from training.config import TrainConfig
from training.data import load_dataset
from training.model import build_motion_model, catmull_rom_weights
from training.train import load_checkpoint, train

TINY = dict(experts=2, hidden=(32, 32), gating_hidden=(8, 8), control_hidden=16, control_latent=8,
            control_disc_hidden=(8, 4), progress=False, threads=1, epochs=1, control_epochs=1, batch_size=64)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, cmu):
    """dataset.npz of 06_02 (the real analysis and features), made by `courtside train --epochs 0`."""
    from courtside.cli import main

    library = tmp_path_factory.mktemp("library")
    shutil.copy(cmu / "06_02.bvh", library / "06_02.bvh")
    out = tmp_path_factory.mktemp("data")
    assert main(["train", "--library", str(library), "--out", str(out), "--epochs", "0", "--control-epochs", "0",
                 "--threads", "1", "--no-progress"]) == 0
    return out / "dataset.npz"


@pytest.fixture(scope="module")
def trained(dataset, tmp_path_factory):
    """architecture -> (bundle, torch model in eval mode with the trained weights)."""
    torch.set_num_threads(1)
    data = load_dataset(dataset)
    out = {}
    for name in arch.ARCHITECTURES:
        config = TrainConfig(dataset=str(dataset), out=str(tmp_path_factory.mktemp(name)), architecture=name, **TINY)
        result = train(config)
        state = load_checkpoint(result["checkpoint"])
        model = build_motion_model(config, data.layout, data.g_mean, data.g_std)
        model.load_state_dict(state["model"])
        out[name] = (load_bundle(result["bundle"]), model.eval(), result)
    return out


@pytest.mark.parametrize("name", arch.ARCHITECTURES)
def test_each_architecture_trains_exports_and_numpy_equals_torch(name, trained, dataset):
    bundle, model, result = trained[name]
    assert result["step"] > 0 and np.isfinite(result["history"][0]["train"])
    assert arch.architecture_of(bundle.metadata) == name
    assert bundle.metadata["config"]["architecture"] == name
    assert bundle.experts == {"lmp": 2, "mann": 2, "pfnn": 4, "mlp": 1}[name]
    assert bool(bundle.layers("gating")) == (name in ("lmp", "mann"))
    if name == "mann":
        assert bundle["gating.0.weight"].shape[0] == 40  # 7 keys x 2 feet contacts + 13 keys x 2 velocity
    data = load_dataset(dataset)
    xn, gn = network.normalise_inputs(bundle, data.X[:500], data.G[:500])
    with torch.no_grad():
        expected = model(torch.from_numpy(xn), torch.from_numpy(gn)).numpy()
        if name != "lmp":
            weights_torch = model.expert_weights(torch.from_numpy(xn), torch.from_numpy(gn)).numpy()
            np.testing.assert_allclose(network.expert_weights(bundle, xn, gn), weights_torch, atol=1e-5)
    runtime = Runtime(bundle)
    batched = runtime.forward(xn, gn)
    assert np.abs(expected).max() > 0.1  # not a trivial output
    assert np.abs(batched - expected).max() < 1e-4
    assert np.abs(network.forward(bundle, xn, gn) - expected).max() < 1e-4
    for i in (0, 7, 123):  # one character at a time
        assert np.abs(runtime.forward(xn[i:i + 1], gn[i:i + 1])[0] - expected[i]).max() < 1e-4


@pytest.mark.parametrize("name", arch.ARCHITECTURES)
def test_each_architecture_drives_the_controller(name, trained, cmu):
    bundle, _, _ = trained[name]
    skeleton = load_clip(cmu / "06_02.bvh").skeleton
    controller = Controller(bundle, skeleton, characters=2, positions=[[0, 0, 0], [0, 2, 0]])
    for _ in range(20):
        results = controller.step(1 / 30)
    for r in results:
        assert np.isfinite(r.contacts).all() and np.isfinite(r.phases).all()
    x, g = controller.build_inputs()
    assert np.isfinite(x).all() and np.isfinite(g).all()


def test_pfnn_global_phase_advances_as_defined(trained, cmu):
    """The pfnn expert weights of every frame are the Catmull-Rom weights of the global phase read from
    the controller's advanced foot phases (left - right, current key), and that phase moves."""
    bundle, _, _ = trained["pfnn"]
    controller = Controller(bundle, load_clip(cmu / "06_02.bvh").skeleton)
    runtime, layout, phases = controller.runtime, bundle.layout, []
    left, right = layout.contact_bones.index("left_foot"), layout.contact_bones.index("right_foot")
    for _ in range(40):
        x, g = controller.build_inputs()
        current = controller.state.phase_future[0, 0]  # (contacts, 2): the current key's phase vectors
        v = current[left] - current[right]
        phase = np.mod(np.arctan2(v[0], v[1]) / (2 * np.pi), 1.0)
        np.testing.assert_allclose(arch.global_phase(g, layout)[0], phase, atol=1e-9)
        xn, gn = runtime.normalise(x, g)
        np.testing.assert_allclose(runtime.expert_weights(gn, xn)[0], arch.catmull_rom_weights([phase])[0],
                                   atol=2e-5)
        phases.append(phase)
        controller.step(1 / 30)
    steps = np.mod(np.diff(phases) + 0.5, 1.0) - 0.5
    assert np.abs(steps).max() > 0  # it advances with the predicted phase updates


def test_global_phase_definition():
    from addon.core.features import FeatureLayout

    layout = FeatureLayout(("hips", "spine"))
    cols = arch.pfnn_phase_columns(layout)
    g = np.zeros((3, layout.gating_size))
    for row, (a, amp) in enumerate([(0.1, 1.0), (0.6, 0.3), (0.95, 2.0)]):
        g[row, cols[0]] = amp * np.array([np.sin(2 * np.pi * a), np.cos(2 * np.pi * a)])
        g[row, cols[1]] = -g[row, cols[0]]  # the right foot half a cycle behind
    np.testing.assert_allclose(arch.global_phase(g, layout), [0.1, 0.6, 0.95], atol=1e-12)
    assert arch.global_phase(np.zeros((1, layout.gating_size)), layout)[0] == 0.0


def test_catmull_rom_phase_function():
    phase = np.linspace(0, 1, 401)[:-1]
    w = arch.catmull_rom_weights(phase)
    np.testing.assert_allclose(w.sum(1), 1.0, atol=1e-12)
    for k in range(4):  # at a control point the weights are that point's alone
        np.testing.assert_allclose(w[k * 100], np.eye(4)[k], atol=1e-12)
    # cyclic: continuous across 1 -> 0, and the spline reproduces a linear blend's midpoint
    np.testing.assert_allclose(arch.catmull_rom_weights([1 - 1e-9])[0], [1, 0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(arch.catmull_rom_weights([0.125])[0], [0.5625, 0.5625, -0.0625, -0.0625])
    np.testing.assert_allclose(catmull_rom_weights(torch.tensor(phase, dtype=torch.float64)).numpy(), w, atol=1e-12)


def test_mann_columns_are_foot_contacts_and_trajectory_velocity():
    from addon.core.features import FeatureLayout
    from addon.core.runtime.encode import CONTROL

    layout = FeatureLayout(("hips", "spine"))
    cols = arch.mann_columns(layout)
    assert len(cols) == 40 and len(set(cols.tolist())) == 40
    contacts = layout.input("contacts")
    x = np.zeros((1, layout.input_size))
    block = x[:, contacts].reshape(1, 7, len(layout.contact_bones))
    block[..., layout.contact_bones.index("left_foot")] = 1.0
    block[..., layout.contact_bones.index("right_foot")] = 2.0
    control = x[:, layout.input("control")].reshape(1, 13, CONTROL.width)
    control[..., CONTROL.velocity] = 3.0
    x[:, contacts] = block.reshape(1, -1)
    x[:, layout.input("control")] = control.reshape(1, -1)
    np.testing.assert_array_equal(x[0, cols], [1.0, 2.0] * 7 + [3.0] * 26)


def test_unknown_architecture_is_a_named_error(trained, tmp_path):
    bundle, _, _ = trained["mlp"]
    meta = dict(bundle.metadata)
    meta["network"] = dict(meta["network"], architecture="lstm")
    with pytest.raises(CourtsideError, match="unknown architecture 'lstm'"):
        save_bundle(tmp_path / "b.npz", bundle.weights, meta)
    meta["network"]["architecture"] = "pfnn"  # 1 expert is not a phase function's 4
    with pytest.raises(CourtsideError, match="4 experts"):
        save_bundle(tmp_path / "b.npz", bundle.weights, meta)
    problems = TrainConfig(dataset="d.npz", architecture="lstm").problems()
    assert any("architecture must be one of lmp, mann, pfnn, mlp" in p for p in problems)


def test_architecture_flag_config_json_and_checkpoint_settings(tmp_path):
    import argparse

    from training.config import add_arguments, config_from_args

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    config = config_from_args(parser.parse_args(["d.npz", "--architecture", "pfnn", "--out", str(tmp_path)]))
    assert config.architecture == "pfnn" and config.to_json()["architecture"] == "pfnn"
    assert TrainConfig.from_json(config.to_json()).architecture == "pfnn"
    assert config.checkpoint_settings()["architecture"] == "pfnn"  # a checkpoint of another one is refused
    assert config_from_args(parser.parse_args(["d.npz"])).architecture == "lmp"
    with pytest.raises(SystemExit):
        parser.parse_args(["d.npz", "--architecture", "lstm"])
