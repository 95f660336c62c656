"""The training engine: dataset file, networks, teacher forcing, resume, processes, bundle, errors.

Tiny configurations on small synthetic datasets written with save_dataset; every training run uses
one torch thread per process so runs in different processes compute bit-identical results.
"""
from __future__ import annotations

import errno
import io
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from addon.core.runtime import network
from addon.core.bundle import load_bundle
from addon.core.errors import CourtsideError
from addon.core.features import KEYS, PAST_KEYS, PHASE_KEYS, FeatureLayout, advance_phases
from training.config import TrainConfig
from training.data import load_dataset, save_dataset
from training.export import export_bundle
from training.model import (ControlAutoencoder, MixtureOfExperts, PhaseFeedback, SequenceUnroll,
                            advance_phases as advance_phases_torch)
from training.train import load_checkpoint, make_motion_optimiser, train

REPO = Path(__file__).resolve().parents[1]
TINY = dict(experts=2, hidden=(32, 32), gating_hidden=(8, 8), control_hidden=16, control_latent=8,
            control_disc_hidden=(8, 4), progress=False, threads=1)


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def synthetic(bones=2, clips=4, frames=150, seed=0, validation_clips=1):
    """X, G, Y with a learnable relation, 8-frame sequences inside clips, the last clip(s) validation."""
    layout = FeatureLayout(tuple(f"bone{i}" for i in range(bones)))
    rng = np.random.default_rng(seed)
    n = clips * frames
    X = rng.normal(size=(n, layout.input_size)).astype(np.float32)
    t = np.arange(n)[:, None] / 30.0
    offset = rng.uniform(size=(1, layout.gating_size // 2))
    amp = rng.uniform(0.2, 1.0, size=(1, layout.gating_size // 2))
    G = np.stack([amp * np.sin(2 * np.pi * (1.5 * t + offset)), amp * np.cos(2 * np.pi * (1.5 * t + offset))],
                 axis=-1).reshape(n, -1).astype(np.float32)
    A = rng.normal(size=(8, layout.output_size)) / np.sqrt(8)
    B = rng.normal(size=(layout.gating_size, layout.output_size)) / np.sqrt(layout.gating_size)
    Y = (np.tanh(X[:, :8] @ A) + 0.2 * G @ B).astype(np.float32)  # a few inputs, a little of the phases
    clip = np.repeat(np.arange(clips), frames)
    sequences = np.array([np.arange(s, s + 8) for s in range(n - 7) if clip[s] == clip[s + 7]])
    validation = clip >= clips - validation_clips
    meta = {"sources": [f"clip{c}.bvh" for c in range(clips)], "settings": {"seed": seed},
            "skeleton": {"names": list(layout.posture_bones), "roles": {"hips": "bone0"}}}
    return X, G, Y, sequences, validation, layout, meta


def make_dataset(path, **kw):
    return save_dataset(path, *synthetic(**kw))


def tiny(dataset, out, **kw) -> TrainConfig:
    return TrainConfig(dataset=str(dataset), out=str(out), **{**TINY, **kw})


# -- the phase update used for teacher forcing ---------------------------------------------------------

def test_torch_phase_rule_equals_core_advance_phases():
    rng = np.random.default_rng(1)
    shape = (500, 7, 5, 2)
    current, update, state = (rng.normal(size=shape) for _ in range(3))
    current[0, 0, 0], state[0, 0, 0] = [0.0, -1.0], [1e-3, -1.0]  # phases either side of the +-0.5 wrap
    update[1, 0, 0] = 0.0  # zero amplitude
    expected = advance_phases(current, update, state)
    got = advance_phases_torch(*(torch.from_numpy(a) for a in (current, update, state))).numpy()
    np.testing.assert_allclose(got, expected, atol=1e-12)
    got32 = advance_phases_torch(*(torch.from_numpy(a.astype(np.float32)) for a in (current, update, state)))
    np.testing.assert_allclose(got32.numpy(), expected, atol=1e-5)


def test_phase_feedback_replaces_keys_now_to_future_from_the_prediction(tmp_path):
    data = make_dataset(tmp_path / "d.npz")
    layout, c = data.layout, len(data.layout.contact_bones)
    feedback = PhaseFeedback(layout, data.g_mean, data.g_std, data.y_mean, data.y_std)
    gn = (data.G[:16] - data.g_mean) / data.g_std
    yn = np.random.default_rng(2).normal(size=(16, layout.output_size)).astype(np.float32)
    nxt = (data.G[1:17] - data.g_mean) / data.g_std
    got = feedback(torch.from_numpy(gn), torch.from_numpy(yn), torch.from_numpy(nxt)).numpy()
    # the same with the numpy rule, through the layout
    y = yn * data.y_std + data.y_mean
    upd = y[:, layout.output("phase_updates")].reshape(16, PHASE_KEYS, c, 4)
    cur = data.G[:16, layout.gate()].reshape(16, KEYS, c, 2)[:, PAST_KEYS:]
    expect = (data.G[1:17].copy())
    view = expect[:, layout.gate()].reshape(16, KEYS, c, 2)
    view[:, PAST_KEYS:] = advance_phases(cur, upd[..., :2], upd[..., 2:])
    expect[:, layout.gate()] = view.reshape(16, -1)
    np.testing.assert_allclose(got * data.g_std + data.g_mean, expect, atol=2e-5)
    np.testing.assert_array_equal(got[:, :PAST_KEYS * c * 2], nxt[:, :PAST_KEYS * c * 2])  # past keys kept


# -- learning --------------------------------------------------------------------------------------------

def test_overfits_one_batch(tmp_path):
    data = make_dataset(tmp_path / "d.npz")
    torch.set_num_threads(1)
    torch.manual_seed(0)
    config = tiny(tmp_path / "d.npz", tmp_path / "run", dropout=0.0, lr=1e-3, weight_decay=0.0)
    model = MixtureOfExperts.from_config(config, data.layout)
    net = SequenceUnroll(model, PhaseFeedback(data.layout, data.g_mean, data.g_std, data.y_mean, data.y_std))
    optimiser, _ = make_motion_optimiser(config, model, steps_per_epoch=1)
    rows = torch.from_numpy(data.training_sequences()[:32])
    X = torch.from_numpy((data.X - data.x_mean) / data.x_std)[rows]
    G = torch.from_numpy((data.G - data.g_mean) / data.g_std)[rows]
    Y = torch.from_numpy((data.Y - data.y_mean) / data.y_std)[rows]
    feedback = torch.rand(32, 7, generator=torch.Generator().manual_seed(0)) < 0.5
    losses = []
    for _ in range(300):
        loss = torch.nn.functional.mse_loss(net(X, G, feedback), Y)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
    assert losses[-1] <= 0.1 * losses[0], (losses[0], losses[-1])


def test_training_run_learns_and_exports(tmp_path):
    make_dataset(tmp_path / "d.npz")
    result = train(tiny(tmp_path / "d.npz", tmp_path / "run", epochs=10, control_epochs=1, lr=1e-3, dropout=0.1))
    history = [r for r in result["history"] if r["model"] == "motion"]
    assert len(history) == 10 and result["step"] == 10 * (429 // 32)
    assert history[-1]["train"] < 0.7 * history[0]["train"]
    assert history[-1]["validation"] < history[0]["validation"]
    bundle = load_bundle(result["bundle"], expect_skeleton=["bone0", "bone1"])
    assert bundle.has_control_model and bundle["control.latent_std"].shape == (8,)
    assert bundle.metadata["dataset"]["hash"] == load_dataset(tmp_path / "d.npz").hash
    assert set(bundle.metadata["versions"]) >= {"courtside", "torch", "numpy"}
    assert (tmp_path / "run" / "config.json").is_file() and (tmp_path / "run" / "history.json").is_file()


# -- resume after a kill -------------------------------------------------------------------------------------

def _training_process(dataset, out, *extra, log_every=0):
    args = [sys.executable, "-m", "training", str(dataset), "--out", str(out), "--epochs", "3",
            "--control-epochs", "1", "--experts", "2", "--hidden", "32,32", "--gating-hidden", "8,8",
            "--threads", "1", "--no-progress", "--config", str(out.parent / "tiny.json"), *extra]
    if log_every:
        args += ["--log-every", str(log_every)]
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")
    return subprocess.Popen(args, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _write_tiny_json(folder: Path, **extra):
    import json

    (folder / "tiny.json").write_text(json.dumps({"control_hidden": 16, "control_latent": 8,
                                                  "control_disc_hidden": [8, 4], **extra}))


def test_resume_after_kill_gives_the_same_steps_and_weights(tmp_path):
    dataset = tmp_path / "d.npz"
    steps = len(make_dataset(dataset, frames=700).training_sequences()) // 32  # 64 steps an epoch
    _write_tiny_json(tmp_path)
    whole = _training_process(dataset, tmp_path / "whole")
    killed = _training_process(dataset, tmp_path / "killed", log_every=1)
    saw_checkpoint, killed_at = False, None
    for line in killed.stdout:
        if line.startswith("epoch 1/4 motion"):
            saw_checkpoint = True
        elif saw_checkpoint and line.startswith("step "):
            killed.send_signal(signal.SIGKILL)
            killed_at = line.strip()
            break
    killed.wait(timeout=60)
    assert killed_at is not None and killed.returncode == -signal.SIGKILL
    state = load_checkpoint(tmp_path / "killed" / "checkpoint.pt")
    # The kill lands in epoch 2 on a quiet machine; on a loaded one this reader can lag the trainer by
    # an epoch or more, which changes where it resumes from, not what it must give.
    assert 1 <= state["epoch"] < 4, f"the kill ({killed_at}) came after epoch {state['epoch']}"
    resumed = _training_process(dataset, tmp_path / "killed", "--resume")
    out, _ = resumed.communicate(timeout=120)
    assert resumed.returncode == 0, out
    assert f"resuming after epoch {state['epoch']}" in out
    whole_out, _ = whole.communicate(timeout=120)
    assert whole.returncode == 0, whole_out

    a = load_checkpoint(tmp_path / "whole" / "checkpoint.pt")
    b = load_checkpoint(tmp_path / "killed" / "checkpoint.pt")
    assert a["step"] == b["step"] == 3 * steps and a["control_step"] == b["control_step"]
    assert a["losses"] == b["losses"]
    for part in ("model", "autoencoder", "discriminator"):
        for name, tensor in a[part].items():
            assert torch.equal(tensor, b[part][name]), f"{part}.{name} differs after resume"
    wa = load_bundle(tmp_path / "whole" / "model.npz").weights
    wb = load_bundle(tmp_path / "killed" / "model.npz").weights
    assert all(np.array_equal(wa[k], wb[k]) for k in wa)


# -- two processes --------------------------------------------------------------------------------------------

def test_two_gloo_processes_give_the_loss_curve_of_one(tmp_path):
    """Same global batches (DistributedSampler order) and the same feedback draws, no dropout: the
    only difference is float32 summation order (a mean of two 16-row means and the gradient
    all-reduce against one 32-row mean), about 1e-7 relative per step. Over 39 Adam steps (and 11
    GAN steps) it measures ~2e-7 relative; the test allows 1e-4, far below the ~1e-2 change of the
    loss from one step to the next, so a wrong split or a missed gradient average still fails."""
    dataset = tmp_path / "d.npz"
    make_dataset(dataset)
    _write_tiny_json(tmp_path, control_dropout=0.0)
    args = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2", "--master-port",
            str(29500 + os.getpid() % 1000), "-m", "training", str(dataset), "--out", str(tmp_path / "two"),
            "--epochs", "3", "--control-epochs", "1", "--experts", "2", "--hidden", "32,32",
            "--gating-hidden", "8,8", "--dropout", "0", "--threads", "1", "--no-progress",
            "--config", str(tmp_path / "tiny.json")]
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    two = subprocess.Popen(args, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    one = train(tiny(dataset, tmp_path / "one", epochs=3, control_epochs=1, dropout=0.0, control_dropout=0.0))
    out, _ = two.communicate(timeout=180)
    assert two.returncode == 0, out
    assert "2 process(es)" in out
    state = load_checkpoint(tmp_path / "two" / "checkpoint.pt")
    assert state["step"] == one["step"] == 3 * (429 // 32)
    deviation = np.abs(np.array(state["losses"]) / np.array(one["losses"]) - 1).max()
    control = np.abs(np.array(state["control_losses"]) / np.array(one["control_losses"]) - 1).max()
    print(f"two processes against one: largest relative loss difference {deviation:.2e}, control {control:.2e}")
    assert deviation < 1e-4 and control < 1e-4
    assert state["control_step"] == one["control_step"] == 450 // 40
    assert state["world"] == 2


# -- the bundle and the numpy forward pass ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def paper_size(tmp_path_factory):
    """A paper-size model (26 bones: 734 + 130 -> 588, 8 experts of 512) exported both ways."""
    folder = tmp_path_factory.mktemp("bundle")
    X, G, Y, seq, val, layout, meta = synthetic(bones=26, clips=2, frames=48)
    data = save_dataset(folder / "d.npz", X, G, Y, seq, val, layout, meta)
    assert (layout.input_size, layout.gating_size, layout.output_size) == (734, 130, 588)
    config = TrainConfig(dataset=str(folder / "d.npz"), control_epochs=1)
    torch.manual_seed(3)
    model = MixtureOfExperts.from_config(config, layout)
    autoencoder = ControlAutoencoder.from_config(config, layout)
    with torch.no_grad():  # non-zero biases, so the blended bias path is tested too
        for p in list(model.parameters()) + list(autoencoder.parameters()):
            if p.dim() == 1 or (p.dim() == 2 and p.shape[0] == config.experts):
                p.normal_(0.0, 0.1)
    sizes = {f16: export_bundle(folder / f"b{int(f16)}.npz", model, data, config, autoencoder, float16=f16)
             for f16 in (False, True)}
    return data, model.eval(), autoencoder.eval(), folder, sizes


def _torch_outputs(model, xn, gn):
    with torch.no_grad():
        return model(torch.from_numpy(xn), torch.from_numpy(gn)).numpy()


def test_numpy_forward_equals_torch_eval(paper_size):
    data, model, autoencoder, folder, sizes = paper_size
    bundle = load_bundle(folder / "b0.npz")
    assert bundle.experts == 8 and bundle["motion.0.weight"].shape == (8, 734, 512)
    xn, gn = network.normalise_inputs(bundle, data.X, data.G)
    expected = _torch_outputs(model, xn, gn)
    assert np.abs(network.forward(bundle, xn, gn) - expected).max() < 1e-4
    for i in range(3):  # one character at a time, and unbatched
        assert np.abs(network.forward(bundle, xn[i], gn[i]) - expected[i]).max() < 1e-4
    np.testing.assert_allclose(network.denormalise_outputs(bundle, expected), expected * data.y_std + data.y_mean)
    control = xn[:, data.layout.input("control")]
    with torch.no_grad():
        z = autoencoder.encoder(torch.from_numpy(control)).numpy()
        c = autoencoder.decoder(torch.from_numpy(z)).numpy()
    assert np.abs(network.control_encode(bundle, control) - z).max() < 1e-4
    assert np.abs(network.control_decode(bundle, z) - c).max() < 1e-4
    np.testing.assert_allclose(bundle["control.latent_mean"], z[~data.validation].mean(0), atol=1e-5)


def test_float16_bundle_is_half_the_size_and_close(paper_size):
    """float16 rounds each weight by up to 2^-11 (4.9e-4) relative; through three blended layers the
    normalised outputs (|y| ~ 1) move by a few 1e-4, so the bound is 5e-3. Norms stay float32."""
    data, model, _, folder, sizes = paper_size
    assert sizes[True] < 0.55 * sizes[False]
    bundle = load_bundle(folder / "b1.npz")
    assert bundle.stored_dtype == "float16" and bundle["motion.0.weight"].dtype == np.float32
    np.testing.assert_array_equal(bundle["norm.x_mean"], data.x_mean)
    xn, gn = network.normalise_inputs(bundle, data.X, data.G)
    assert np.abs(network.forward(bundle, xn, gn) - _torch_outputs(model, xn, gn)).max() < 5e-3


def test_bundle_for_another_skeleton_is_refused(paper_size):
    folder = paper_size[3]
    names = [f"bone{i}" for i in range(26)]
    assert load_bundle(folder / "b0.npz", expect_skeleton=names).skeleton_names == tuple(names)
    with pytest.raises(CourtsideError, match="another skeleton") as err:
        load_bundle(folder / "b0.npz", expect_skeleton=names[:-1] + ["Tail"])
    assert "b0.npz" in str(err.value) and "bone25" in str(err.value)


@pytest.mark.parametrize("damage", ["truncate", "garbage", "no_metadata"])
def test_corrupt_bundle_gives_a_clear_error(paper_size, tmp_path, damage):
    path = tmp_path / "bad.npz"
    raw = (paper_size[3] / "b0.npz").read_bytes()
    if damage == "truncate":
        path.write_bytes(raw[: len(raw) // 2])
    elif damage == "garbage":
        path.write_bytes(b"not a bundle" * 100)
    else:
        np.savez(path, **{"motion.0.weight": np.zeros((2, 2, 2), np.float32)})
    with pytest.raises(CourtsideError) as err:
        load_bundle(path)
    assert str(path) in str(err.value)


# -- dataset errors ---------------------------------------------------------------------------------------

def test_dataset_round_trip_and_norms(tmp_path):
    arrays = synthetic()
    saved = save_dataset(tmp_path / "d.npz", *arrays)
    loaded = load_dataset(tmp_path / "d.npz")
    assert loaded.hash == saved.hash and len(loaded.hash) == 40
    np.testing.assert_array_equal(loaded.X, arrays[0])
    train_rows = ~arrays[4]
    np.testing.assert_allclose(loaded.y_mean, arrays[2][train_rows].mean(0), atol=1e-5)
    assert loaded.layout == arrays[5] and loaded.meta["settings"] == {"seed": 0}
    X, G = arrays[0].copy(), arrays[1].copy()
    X[:, 5] = 3.0  # a constant column: std 1, not 0
    assert save_dataset(tmp_path / "c.npz", X, G, *arrays[2:]).x_std[5] == 1.0
    assert not list(tmp_path.glob(".*.tmp"))


def test_empty_dataset_is_refused(tmp_path):
    X, G, Y, seq, val, layout, meta = synthetic()
    with pytest.raises(CourtsideError, match="empty"):
        save_dataset(tmp_path / "d.npz", X[:0], G[:0], Y[:0], seq[:0], val[:0], layout, meta)
    with pytest.raises(CourtsideError, match="no frame sequences"):
        save_dataset(tmp_path / "d.npz", X, G, Y, seq[:0], val, layout, meta)
    assert not (tmp_path / "d.npz").exists()


def test_nan_feature_names_the_array_row_column_and_block(tmp_path):
    X, G, Y, seq, val, layout, meta = synthetic()
    column = layout.input("posture").start + 7
    X[42, column] = np.nan
    with pytest.raises(CourtsideError, match=r"X has a non-finite value \(nan\) at row 42, column "
                                             rf"{column}: block 'posture', column 7"):
        save_dataset(tmp_path / "d.npz", X, G, Y, seq, val, layout, meta)
    X[42, column] = 0.0
    Y[3, layout.output("phase_updates").start] = np.inf
    with pytest.raises(CourtsideError, match="Y has a non-finite value .* block 'phase_updates'"):
        save_dataset(tmp_path / "d.npz", X, G, Y, seq, val, layout, meta)


def test_layout_mismatch_is_refused(tmp_path):
    X, G, Y, seq, val, layout, meta = synthetic()
    with pytest.raises(CourtsideError, match="layout mismatch: X has shape"):
        save_dataset(tmp_path / "d.npz", X[:, :-1], G, Y, seq, val, layout, meta)
    save_dataset(tmp_path / "d.npz", X, G, Y, seq, val, layout, meta)
    with pytest.raises(CourtsideError, match="layout mismatch: the dataset has 2 posture bones"):
        load_dataset(tmp_path / "d.npz", expect_layout=FeatureLayout(("a", "b", "c")))
    # a file whose stored layout is not what this version computes
    with np.load(tmp_path / "d.npz") as npz:
        arrays = dict(npz)
    import json

    bad = json.loads(arrays["layout"].tobytes())
    bad["inputs"]["control"] = [0, 999]
    arrays["layout"] = np.frombuffer(json.dumps(bad).encode(), np.uint8)
    np.savez(tmp_path / "e.npz", **arrays)
    with pytest.raises(CourtsideError, match="layout mismatch"):
        load_dataset(tmp_path / "e.npz")


def test_corrupt_dataset_is_refused(tmp_path):
    make_dataset(tmp_path / "d.npz")
    raw = (tmp_path / "d.npz").read_bytes()
    (tmp_path / "t.npz").write_bytes(raw[: len(raw) // 3])
    with pytest.raises(CourtsideError, match="corrupt or truncated") as err:
        load_dataset(tmp_path / "t.npz")
    assert "t.npz" in str(err.value)
    with pytest.raises(CourtsideError, match="no such dataset"):
        load_dataset(tmp_path / "missing.npz")


# -- full disk while checkpointing -----------------------------------------------------------------------------

def test_full_disk_while_checkpointing_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    make_dataset(tmp_path / "d.npz")
    config = tiny(tmp_path / "d.npz", tmp_path / "run", epochs=3, control_epochs=0)
    real_save, calls = torch.save, []

    def disk_fills_on_second_checkpoint(obj, f, *args, **kw):
        calls.append(1)
        if len(calls) < 2:
            return real_save(obj, f, *args, **kw)
        buffer = io.BytesIO()
        real_save(obj, buffer)
        f.write(buffer.getvalue()[: buffer.tell() // 2])  # half written, then the disk is full
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(torch, "save", disk_fills_on_second_checkpoint)
    with pytest.raises(CourtsideError, match="No space left on device.*last good checkpoint is kept") as err:
        train(config)
    assert "checkpoint.pt" in str(err.value)
    monkeypatch.setattr(torch, "save", real_save)
    state = load_checkpoint(tmp_path / "run" / "checkpoint.pt")
    assert state["epoch"] == 1 and not list((tmp_path / "run").glob(".*.tmp"))
    done = train(config, resume=True)
    assert done["epoch"] == 3 and done["step"] == 3 * (429 // 32)


# -- a damaged newest checkpoint -------------------------------------------------------------------------------

def _weights(state):
    return {f"{part}.{k}": v for part in ("model", "autoencoder", "discriminator") for k, v in state[part].items()}


def test_every_checkpoint_keeps_the_one_before(tmp_path):
    make_dataset(tmp_path / "d.npz")
    train(tiny(tmp_path / "d.npz", tmp_path / "run", epochs=2, control_epochs=1))
    run = tmp_path / "run"
    assert load_checkpoint(run / "checkpoint.pt")["epoch"] == 3
    assert load_checkpoint(run / "checkpoint.previous.pt")["epoch"] == 2
    assert sorted(p.name for p in run.iterdir() if p.name.startswith(".")) == []


@pytest.mark.parametrize("damage", ["truncated", "zeros", "missing"])
def test_a_damaged_newest_checkpoint_falls_back_to_the_previous_one_and_says_so(tmp_path, capsys, damage):
    make_dataset(tmp_path / "d.npz")
    whole = train(tiny(tmp_path / "d.npz", tmp_path / "whole", epochs=2, control_epochs=1))
    config = tiny(tmp_path / "d.npz", tmp_path / "run", epochs=2, control_epochs=1)
    train(config)
    newest = tmp_path / "run" / "checkpoint.pt"
    if damage == "truncated":
        newest.write_bytes(newest.read_bytes()[: newest.stat().st_size // 2])
    elif damage == "zeros":
        newest.write_bytes(b"\0" * newest.stat().st_size)
    else:
        newest.unlink()
    damaged = None if damage == "missing" else newest.read_bytes()
    capsys.readouterr()
    resumed = train(config, resume=True)
    err = capsys.readouterr().err
    assert "resuming from the previous checkpoint" in err and "checkpoint.previous.pt" in err
    assert "after epoch 2" in err
    if damage != "missing":
        assert "not a readable checkpoint" in err and "moved it to checkpoint.corrupt.pt" in err
        assert (tmp_path / "run" / "checkpoint.corrupt.pt").read_bytes() == damaged  # kept for a look
    # the epoch lost with the damaged file is trained again, to the same numbers
    assert resumed["step"] == whole["step"] and resumed["losses"] == whole["losses"]
    a, b = load_checkpoint(tmp_path / "whole" / "checkpoint.pt"), load_checkpoint(newest)
    assert all(torch.equal(t, _weights(b)[k]) for k, t in _weights(a).items())
    assert load_checkpoint(tmp_path / "run" / "checkpoint.previous.pt")["epoch"] == 2  # a good fallback again


def test_both_checkpoints_damaged_is_one_clear_error(tmp_path):
    make_dataset(tmp_path / "d.npz")
    config = tiny(tmp_path / "d.npz", tmp_path / "run", epochs=2, control_epochs=0)
    train(config)
    for name in ("checkpoint.pt", "checkpoint.previous.pt"):
        (tmp_path / "run" / name).write_bytes(b"junk")
    with pytest.raises(CourtsideError, match="not a readable checkpoint.*previous checkpoint .* is not usable either"):
        train(config, resume=True)
    assert (tmp_path / "run" / "checkpoint.pt").read_bytes() == b"junk"  # nothing moved when nothing can be used


class _Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


def test_a_pickled_fallback_checkpoint_never_executes(tmp_path):
    make_dataset(tmp_path / "d.npz")
    config = tiny(tmp_path / "d.npz", tmp_path / "run", epochs=2, control_epochs=0)
    train(config)
    marker = tmp_path / "executed"
    torch.save({"format": "courtside-checkpoint", "version": 1, "x": _Payload(marker)},
               tmp_path / "run" / "checkpoint.previous.pt")
    (tmp_path / "run" / "checkpoint.pt").write_bytes(b"junk")
    with pytest.raises(CourtsideError, match="is not usable either"):
        train(config, resume=True)
    assert not marker.exists()


def test_existing_run_needs_resume_and_same_settings(tmp_path):
    make_dataset(tmp_path / "d.npz")
    train(tiny(tmp_path / "d.npz", tmp_path / "run", epochs=1, control_epochs=0))
    with pytest.raises(CourtsideError, match="--resume"):
        train(tiny(tmp_path / "d.npz", tmp_path / "run", epochs=1, control_epochs=0))
    with pytest.raises(CourtsideError, match="other settings"):
        train(tiny(tmp_path / "d.npz", tmp_path / "run", epochs=1, control_epochs=0, experts=3), resume=True)
    (tmp_path / "run" / "checkpoint.pt").write_bytes(b"\0" * 100)
    with pytest.raises(CourtsideError, match="not a readable checkpoint"):
        train(tiny(tmp_path / "d.npz", tmp_path / "run", epochs=1, control_epochs=0), resume=True)


def test_courtside_train_command(tmp_path, capsys):
    import argparse

    from courtside.commands import train as command

    make_dataset(tmp_path / "d.npz")
    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    _write_tiny_json(tmp_path)
    args = parser.parse_args([str(tmp_path / "d.npz"), "--out", str(tmp_path / "run"), "--epochs", "1",
                              "--control-epochs", "1", "--experts", "2", "--hidden", "16,16", "--threads", "1",
                              "--config", str(tmp_path / "tiny.json"), "--no-progress", "--float16"])
    assert command.run(args) == 0
    assert "bundle" in capsys.readouterr().out
    assert load_bundle(tmp_path / "run" / "model.npz").stored_dtype == "float16"
    args = parser.parse_args([str(tmp_path / "missing.npz"), "--out", str(tmp_path / "run2")])
    assert command.run(args) == 1


# -- unknown targets (a ball-track gap: `dataset.ball_target_mask`) ------------------------------------

def _masked(seed=0):
    X, G, Y, seq, val, layout, meta = synthetic(seed=seed)
    known = np.random.default_rng(seed + 1).uniform(size=Y.shape) > 0.2
    return X, G, Y, seq, val, layout, meta, known


def test_norms_of_unknown_targets_come_from_the_known_ones_only(tmp_path):
    X, G, Y, seq, val, layout, meta, known = _masked()
    save_dataset(tmp_path / "d.npz", X, G, Y, seq, val, layout, meta, y_known=known)
    loaded = load_dataset(tmp_path / "d.npz")
    np.testing.assert_array_equal(loaded.y_known, known)
    reference = np.ma.masked_array(Y[~val].astype(np.float64), mask=~known[~val])
    np.testing.assert_allclose(loaded.y_mean, reference.mean(axis=0).filled(), atol=1e-5)
    np.testing.assert_allclose(loaded.y_std, reference.std(axis=0).filled(), rtol=1e-5)
    with pytest.raises(CourtsideError, match="y_known"):
        save_dataset(tmp_path / "e.npz", X, G, Y, seq, val, layout, meta, y_known=known[:, :-1])


def test_unknown_targets_have_no_say_in_training(tmp_path):
    """Two runs whose unknown targets differ (0 against 1000) take the same steps to the same
    weights: the unknown entries are out of the loss and of the norms. Without the mask they are not."""
    X, G, Y, seq, val, layout, meta, known = _masked()
    other = np.where(known, Y, 1000.0).astype(np.float32)
    for name, y, mask in (("a", Y, known), ("b", other, known), ("c", other, None)):
        save_dataset(tmp_path / f"{name}.npz", X, G, y, seq, val, layout, meta, y_known=mask)
        train(tiny(tmp_path / f"{name}.npz", tmp_path / name, epochs=2, control_epochs=0))
    state = {n: load_checkpoint(tmp_path / n / "checkpoint.pt") for n in "abc"}
    assert state["a"]["losses"] == state["b"]["losses"]
    assert state["a"]["history"][-1]["validation"] == state["b"]["history"][-1]["validation"]
    for name, tensor in state["a"]["model"].items():
        assert torch.equal(tensor, state["b"]["model"][name]), name
    assert state["c"]["losses"] != state["a"]["losses"]


def test_start_row_is_a_standing_one_hand_dribble_else_a_standing_row(tmp_path):
    from addon.core.features import BALL_KEYS, BALL_PER_KEY, CONTROL_PER_KEY, KEYS, PAST_KEYS
    from addon.core.runtime.encode import BALL, CONTROL
    from training.export import start_row

    X, G, Y, seq, val, layout, meta = synthetic()
    n = len(X)
    control = X[:, layout.input("control")].reshape(n, KEYS, CONTROL_PER_KEY)
    ball = X[:, layout.input("ball")].reshape(n, BALL_KEYS, BALL_PER_KEY)
    contacts = X[:, layout.input("contacts")].reshape(n, BALL_KEYS, -1)
    ball[:, -1] = 0.0  # no ball under control anywhere, every root moving at 2 m/s ...
    control[:, PAST_KEYS, CONTROL.velocity] = (2.0, 0.0)
    control[[40, 90, n - 5], PAST_KEYS, CONTROL.velocity] = 0.0  # ... but rows 40, 90 and a validation row
    X[:, layout.input("control")] = control.reshape(n, -1)
    X[:, layout.input("ball")] = ball.reshape(n, -1)
    data = save_dataset(tmp_path / "a.npz", X, G, Y, seq, val, layout, meta)
    assert start_row(data) in (40, 90)  # standing training rows (no dribble anywhere)
    ball[90, -1, BALL.weight] = 1.0
    ball[90, -1, BALL.position] = (0.3, -0.2, 0.9)
    ball[90, -1, BALL.velocity] = (0.0, 0.0, 0.2)
    contacts[90, -1] = (1, 1, 0, 1, 0)  # feet, right hand on the ball
    X[:, layout.input("ball")] = ball.reshape(n, -1)
    X[:, layout.input("contacts")] = contacts.reshape(n, -1)
    assert start_row(save_dataset(tmp_path / "b.npz", X, G, Y, seq, val, layout, meta)) == 90
    contacts[90, -1, 2] = 1  # both hands: a hold, not a one-hand dribble
    X[:, layout.input("contacts")] = contacts.reshape(n, -1)
    assert start_row(save_dataset(tmp_path / "c.npz", X, G, Y, seq, val, layout, meta)) in (40, 90)


@pytest.mark.skipif(sys.platform == "win32", reason="SIGINT to itself is POSIX (Windows cancels by terminate)")
def test_a_cancel_during_the_checkpoint_waits_for_its_history(tmp_path):
    """The Blender panel cancels a run with SIGINT. Arriving between checkpoint.pt and history.json,
    it left the history an epoch behind: the panel said "after epoch 5" and `--resume` went on from 6
    (a flaky CI run of tests/test_blender_training.py). The pair is written whole, then interrupted."""
    from training.train import interrupts_deferred

    written = []
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        with interrupts_deferred():
            written.append("checkpoint")
            os.kill(os.getpid(), signal.SIGINT)  # the cancel, between the two writes
            written.append("history")
    assert written == ["checkpoint", "history"]
    assert signal.getsignal(signal.SIGINT) is before
    with interrupts_deferred():  # nothing sent: nothing raised
        written.append("again")
    assert written[-1] == "again"
