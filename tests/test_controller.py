"""The run-time controller: numpy network = torch, inputs built as the dataset builds them, batching,
long random runs, styles, the ball, foot locking, control presets, `courtside synthesize`.

A tiny bundle (2 experts, hidden 32) is trained once from two CMU clips; the tests that need a
network that has really learned (responsiveness, foot skating) use presets/models/default.npz and
are skipped while it is not there.
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from addon.core import quat
from addon.core.bundle import load_bundle
from addon.core.control_curves import (CHANNEL_NAMES, control_presets, curves_from_json, load_control_preset,
                                       read_control_preset)
from addon.core.control_mapping import Controls
from addon.core.runtime import network
from addon.core.runtime.ball_physics import push_out_of_torso
from addon.core.runtime.channels import control_values
from addon.core.runtime.controller import Controller
from addon.core.runtime.metrics import foot_skating, responsiveness
from addon.core.runtime.network import Runtime
from addon.core.runtime.pose import rotations_from_axes
from addon.core.runtime.settings import ControllerSettings
from addon.core.errors import CourtsideError
from addon.core.runtime.foot_ik import apply_two_bone, two_bone_ik
from addon.core.features import FRAME_S
from addon.core.library import load_clip
from addon.core.motion_features import FORWARD_AXIS, UP_AXIS
from addon.core.styles import Style, StyleNoise, get_style, load_styles, read_style

REPO = Path(__file__).resolve().parents[1]
DEFAULT = REPO / "presets" / "models" / "default.npz"
DT = 1.0 / 30.0


# -- fixtures ------------------------------------------------------------------------------------------

@pytest.fixture(scope="session")
def tiny(tmp_path_factory, cmu):
    """(bundle, skeleton): a tiny network trained for two epochs on 06_02 and 06_03."""
    from courtside.cli import main

    library = tmp_path_factory.mktemp("library")
    for name in ("06_02.bvh", "06_03.bvh"):
        shutil.copy(cmu / name, library / name)
    out = tmp_path_factory.mktemp("tiny")
    code = main(["train", "--library", str(library), "--out", str(out), "--epochs", "2", "--experts", "2",
                 "--hidden", "32,32", "--gating-hidden", "16,16", "--control-epochs", "1", "--threads", "1",
                 "--no-progress"])
    assert code == 0
    return load_bundle(out / "model.npz"), load_clip(cmu / "06_02.bvh").skeleton


@pytest.fixture(scope="session")
def default(cmu):
    if not DEFAULT.is_file():
        pytest.skip(f"{DEFAULT.relative_to(REPO)} is not there yet")
    return load_bundle(DEFAULT), load_clip(cmu / "06_02.bvh").skeleton


def settled(bundle, skeleton, **kw):
    kw.setdefault("positions", [[0.0, 0.0, 0.0]] * kw.get("characters", 1))
    return Controller(bundle, skeleton, **kw)


# -- the network ---------------------------------------------------------------------------------------

def torch_model(bundle):
    import torch

    from training.model import MixtureOfExperts

    L = bundle.layout
    motion, gating = bundle.layers("motion"), bundle.layers("gating")
    model = MixtureOfExperts(L.input_size, L.gating_size, L.output_size, bundle.experts,
                             [w.shape[2] for w, _ in motion[:-1]], [w.shape[1] for w, _ in gating[:-1]], dropout=0.0)
    with torch.no_grad():
        for layer, (w, b) in zip(model.gating.layers, gating):
            layer.weight.copy_(torch.from_numpy(w.T))
            layer.bias.copy_(torch.from_numpy(b))
        for layer, (w, b) in zip(model.motion.layers, motion):
            layer.weight.copy_(torch.from_numpy(w).permute(1, 0, 2))
            layer.bias.copy_(torch.from_numpy(b))
    return model.eval()


def test_numpy_runtime_equals_torch_forward(tiny):
    import torch

    bundle, _ = tiny
    rng = np.random.default_rng(0)
    x = rng.normal(size=(1000, bundle.layout.input_size)).astype(np.float32)
    g = rng.normal(size=(1000, bundle.layout.gating_size)).astype(np.float32)
    with torch.no_grad():
        expected = torch_model(bundle)(torch.from_numpy(x), torch.from_numpy(g)).numpy()
    runtime = Runtime(bundle)
    batched = runtime.forward(x, g)
    assert np.abs(batched - expected).max() < 1e-4
    single = np.concatenate([runtime.forward(x[i:i + 1], g[i:i + 1]) for i in range(0, 1000, 97)])
    assert np.abs(single - expected[::97]).max() < 1e-4
    assert np.abs(batched - network.forward(bundle, x, g)).max() < 1e-4


@pytest.mark.parametrize("which", ["tiny", "default"])
def test_runtime_batches_of_every_padding_tier_equal_row_by_row(which, request):
    """Batches are padded to 4 / 8 / 16 / 24 columns inside (zero columns); every size gives each
    character what it gets alone and what runtime.network.forward gives, and results are new arrays."""
    bundle, _ = request.getfixturevalue(which)
    runtime = Runtime(bundle)
    rng = np.random.default_rng(3)
    x = rng.normal(size=(40, bundle.layout.input_size))  # float64 in: converted
    g = rng.normal(size=(40, bundle.layout.gating_size))
    alone = np.concatenate([runtime.forward(x[i:i + 1], g[i:i + 1]) for i in range(40)])
    assert np.abs(alone - network.forward(bundle, x, g)).max() < 1e-5
    for rows in (2, 3, 4, 5, 8, 9, 10, 16, 17, 24, 25, 40):
        got = runtime.forward(x[:rows], g[:rows])
        assert got.shape == (rows, bundle.layout.output_size) and got.dtype == np.float32
        assert np.abs(got - alone[:rows]).max() < 1e-5, rows
        again = got.copy()
        runtime.forward(x[rows:2 * rows] if 2 * rows <= 40 else x[:rows] * 0.5, g[:rows])
        assert np.array_equal(got, again)  # not a view of the runtime's buffers
    weights = runtime.expert_weights(g[:10])
    assert np.allclose(weights.sum(axis=1), 1, atol=1e-6) and (weights > 0).all()
    assert runtime.forward(x[:0], g[:0]).shape == (0, bundle.layout.output_size)


def test_runtime_elu_is_bit_identical_to_the_where_form():
    from addon.core.runtime.network import elu_into

    rng = np.random.default_rng(0)
    bits = rng.integers(0, 2 ** 32, size=1_000_000, dtype=np.uint64).astype(np.uint32)
    x = np.concatenate([bits.view(np.float32), np.array(
        [0.0, -0.0, 1e-45, -1e-45, 1e-38, -1e-38, -1e-8, -87.0, -88.8, -104.0, -np.inf, np.inf, 3e38, np.nan],
        np.float32)])
    expected = np.where(x > 0, x, np.expm1(np.minimum(x, 0)))
    got = elu_into(x, np.empty_like(x), np.empty_like(x))
    nan = np.isnan(x)
    assert np.array_equal(np.isnan(got), nan)  # NaN stays NaN (its payload may differ)
    assert np.array_equal(got[~nan].view(np.uint32), expected[~nan].view(np.uint32))


def test_rotations_from_axes_invert_the_posture_features(cmu):
    clip = load_clip(cmu / "06_02.bvh")
    g_rot, _ = clip.world()
    g_rot = g_rot[::25]
    got = rotations_from_axes(quat.rotate(g_rot, FORWARD_AXIS), quat.rotate(g_rot, UP_AXIS))
    assert quat.angle_between(got, g_rot).max() < 1e-6


# -- controls ---------------------------------------------------------------------------------------------

def test_control_values_read_dicts_controls_and_arrays():
    c = Controls(move_x=0.5, move_y=-0.25, turn=0.1, dribble_y=-1.0, shoot=1.0)
    from_controls = control_values(c)
    from_dict = control_values({"move_x": 0.5, "move_y": -0.25, "turn": 0.1, "dribble_y": -1.0, "shoot": 1.0})
    np.testing.assert_array_equal(from_controls, from_dict)
    np.testing.assert_array_equal(control_values(from_dict), from_dict)
    neutral = control_values(None)
    assert neutral[CHANNEL_NAMES.index("dribble_height")] == 0.5 and neutral.sum() == 1.0


def test_a_turn_given_per_step_equals_the_same_turn_rate(tiny):
    bundle, skeleton = tiny
    by_rate, by_delta = settled(bundle, skeleton), settled(bundle, skeleton)
    for _ in range(45):
        a = by_rate.step(DT, {"move_x": 0.5, "turn": 1 / 3})[0]
        b = by_delta.step(DT, Controls.from_dict({"move_x": 0.5, "turn": 1 / 3}))[0]
    assert np.abs(by_rate.state.heading - by_delta.state.heading).max() < 1e-9
    np.testing.assert_allclose(a.positions, b.positions, atol=1e-6)
    assert math.degrees(by_rate.state.heading[0]) == pytest.approx(45 * 120 / 30, rel=1e-9)


def test_time_steps_other_than_a_network_frame(tiny):
    bundle, skeleton = tiny
    c = settled(bundle, skeleton)
    assert c.step(0.01)[0].frame == 0 and c.step(0.01)[0].frame == 0
    assert c.step(0.0134)[0].frame == 1  # 0.0334 s: one frame, the rest carried over
    assert c.step(0.1)[0].frame == 4


# -- batching -------------------------------------------------------------------------------------------

def test_batched_characters_equal_single_controllers(tiny):
    bundle, skeleton = tiny
    styles = [Style("a", 0, 0.0), Style("b", 3, 0.5), Style("c", 7, 0.75)]
    positions = [[0.0, 0.0, 0.0], [2.0, 1.0, 0.0], [-1.0, 3.0, 0.0]]
    yaws = [0.0, 1.0, -2.0]
    controls = [{"move_x": 1.0}, {"move_y": -0.7, "turn": 0.2}, {"move_x": 0.4, "dribble_y": 0.9, "sprint": 1.0}]
    batched = Controller(bundle, skeleton, characters=3, style=styles, positions=positions, yaws=yaws)
    singles = [Controller(bundle, skeleton, style=styles[i], positions=[positions[i]], yaws=yaws[i]) for i in range(3)]
    for _ in range(40):
        together = batched.step(DT, controls)
        alone = [s.step(DT, controls[i])[0] for i, s in enumerate(singles)]
    for a, b in zip(together, alone):
        np.testing.assert_allclose(a.positions, b.positions, atol=1e-4)
        assert quat.angle_between(a.rotations, b.rotations).max() < 1e-3
        np.testing.assert_allclose(a.ball, b.ball, atol=1e-4)


# -- long runs ------------------------------------------------------------------------------------------------

def random_controls(rng, seconds):
    """Piecewise-constant random controls, a new set every 0.5-3 s (neutral, moves, turns, spins,
    dribble moves, holds and shots all happen)."""
    frames = int(seconds * 30)
    out = np.empty((frames, len(CHANNEL_NAMES)))
    f = 0
    while f < frames:
        span = int(rng.uniform(0.5, 3.0) * 30)
        v = np.zeros(len(CHANNEL_NAMES))
        if rng.random() > 0.2:
            angle, r = rng.uniform(-np.pi, np.pi), math.sqrt(rng.random())
            v[0:2] = r * math.cos(angle), r * math.sin(angle)
        v[2] = rng.uniform(-0.5, 0.5) if rng.random() < 0.4 else 0.0
        v[3] = float(rng.random() < 0.2)
        v[4] = rng.choice([-1.0, 1.0]) if rng.random() < 0.05 else 0.0
        v[5:7] = rng.uniform(-1, 1, 2) if rng.random() < 0.5 else 0.0
        v[7:9] = rng.uniform(0, 1, 2)
        v[9] = float(rng.random() < 0.1)
        v[10] = float(rng.random() < 0.1)
        out[f:f + span] = v
        f += span
    return out


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096


def long_run(bundle, skeleton, steps, seed):
    controller = settled(bundle, skeleton)
    s = controller.settings
    values = random_controls(np.random.default_rng(seed), steps / 30 + 3)
    hips_z = np.empty(steps)
    extent = np.empty(steps)
    ball_z = np.empty(steps)
    torso_gap = np.empty(steps)
    finite = True
    rss = None
    neck = controller.rig.neck
    for f in range(steps):
        if f == 2000:
            rss = _rss_bytes()
        r = controller.step(DT, values[f])[0]
        finite &= bool(np.isfinite(r.positions).all() and np.isfinite(r.ball).all()
                       and np.isfinite(r.rotations).all() and np.isfinite(r.phases).all())
        hips_z[f] = r.root_translation[2] - r.root[2]
        extent[f] = np.abs(r.positions - r.root).max()
        ball_z[f] = r.ball[2]
        a, b = r.positions[0], r.positions[neck]
        t = np.clip(np.dot(r.ball - a, b - a) / np.dot(b - a, b - a), 0, 1)
        torso_gap[f] = np.linalg.norm(r.ball - (a + t * (b - a))) - s.torso_radius - s.ball_radius
    return dict(finite=finite, hips_z=hips_z, extent=extent, ball_z=ball_z, torso_gap=torso_gap,
                rss_growth=_rss_bytes() - rss if rss is not None else 0, controller=controller)


def test_6000_steps_of_random_control_stay_finite_bounded_and_flat_in_memory(tiny):
    """200 s of random control: the last third no wider than twice the first two thirds, memory flat
    (18,000 steps until the suite had to fit 15 minutes: it was its slowest test at 2 minutes)."""
    bundle, skeleton = tiny
    run = long_run(bundle, skeleton, 6000, seed=1)
    s = run["controller"].settings
    assert run["finite"]
    assert 0.3 < run["hips_z"].min() and run["hips_z"].max() < 2.0, (run["hips_z"].min(), run["hips_z"].max())
    # A two-epoch network makes odd poses (its hips wander up to a few metres from the root), but
    # nothing grows without bound; the default network's poses stay within 2.5 m (below).
    assert run["extent"].max() < 10.0
    assert run["extent"][-2000:].max() < 2 * run["extent"][:4000].max() + 1.0
    assert run["ball_z"].min() >= s.ball_radius - 1e-9
    assert run["torso_gap"].min() > -1e-6
    assert run["rss_growth"] < 16 * 2 ** 20, run["rss_growth"]


def test_default_network_random_run(default):
    bundle, skeleton = default
    run = long_run(bundle, skeleton, 2700, seed=2)
    s = run["controller"].settings
    assert run["finite"]
    assert 0.5 < run["hips_z"].min() and run["hips_z"].max() < 1.5
    assert run["extent"].max() < 2.5
    assert run["ball_z"].min() >= s.ball_radius - 1e-9 and run["torso_gap"].min() > -1e-6


# -- styles ----------------------------------------------------------------------------------------------------

def _motion(bundle, skeleton, style, frames=60):
    c = settled(bundle, skeleton, style=style)
    return np.stack([c.step(DT, {"move_x": 0.6, "dribble_y": 0.5})[0].positions for _ in range(frames)])


def test_styles_amplitude_zero_is_deterministic_and_seeds_repeat(tiny):
    bundle, skeleton = tiny
    plain = _motion(bundle, skeleton, None)
    np.testing.assert_array_equal(plain, _motion(bundle, skeleton, "steady"))
    np.testing.assert_array_equal(plain, _motion(bundle, skeleton, Style("zero", 99, 0.0)))
    lively = _motion(bundle, skeleton, Style("x", 5, 0.5))
    np.testing.assert_array_equal(lively, _motion(bundle, skeleton, Style("y", 5, 0.5)))
    other = _motion(bundle, skeleton, Style("z", 6, 0.5))
    assert np.abs(lively - other).max() > 1e-3
    assert np.abs(lively - plain).max() > 1e-3
    loose = _motion(bundle, skeleton, "loose", frames=200)  # crosses two seed blends
    assert np.isfinite(loose).all()
    np.testing.assert_array_equal(loose, _motion(bundle, skeleton, "loose", frames=200))


def test_a_style_fades_in_after_an_unstyled_warm_up(tiny):
    """A styled warm-up could settle with the ball out of the hands (the take then starts with it on
    the floor): the warm-up runs without the style, which then fades in over style_fade_in_s."""
    bundle, skeleton = tiny
    plain, styled = settled(bundle, skeleton), settled(bundle, skeleton, style=Style("x", 5, 0.5))
    np.testing.assert_array_equal(plain.state.g_pos, styled.state.g_pos)
    np.testing.assert_array_equal(plain.state.ball_pos, styled.state.ball_pos)
    gaps = []
    for _ in range(40):
        a, b = (c.step(DT, {"move_x": 0.6, "dribble_y": 0.5})[0].positions for c in (plain, styled))
        gaps.append(np.abs(a - b).max())
    fade = int(round(ControllerSettings().style_fade_in_s / DT))
    assert gaps[0] < 0.1 * max(gaps[fade:])  # nothing of the style in the first frame yet ...
    assert max(gaps[fade:]) > 1e-3  # ... all of it once faded in
    at_once = settled(bundle, skeleton, style=Style("x", 5, 0.5), settings=ControllerSettings(style_fade_in_s=0.0))
    first = at_once.step(DT, {"move_x": 0.6, "dribble_y": 0.5})[0].positions
    plain2 = settled(bundle, skeleton).step(DT, {"move_x": 0.6, "dribble_y": 0.5})[0].positions
    assert np.abs(first - plain2).max() > gaps[0]


def test_a_style_fades_while_the_character_misses_the_commanded_velocity(tiny):
    """style_weight: all of the style's noise while the network's velocity is within
    style_velocity_error[0] of the command, none from [1] on, linear between; it drops at once and
    comes back over style_recover_s."""
    from addon.core.runtime.encode import CONTROL, NOW

    bundle, skeleton = tiny
    s = ControllerSettings(style_velocity_error=(0.3, 0.8), style_recover_s=1.0)
    c = settled(bundle, skeleton, style=Style("x", 5, 0.5), settings=s)
    now = c.state.traj[:, NOW, CONTROL.velocity].copy()
    assert c._style_follow([0], now + [[0.0, 0.55]])[0] == pytest.approx(0.5)  # halfway between the two
    assert c._style_follow([0], now)[0] == pytest.approx(0.5 + DT)  # back at 1 / style_recover_s a second
    assert c._style_follow([0], now + [[-0.9, 0.0]])[0] == 0.0  # at once
    for _ in range(29):
        c._style_follow([0], now + [[0.1, 0.1]])
    assert c.state.style_weight[0] == pytest.approx(29 * DT)
    c._style_follow([0], now + [[0.1, 0.1]])
    assert c.state.style_weight[0] == pytest.approx(1.0)  # all of it after style_recover_s


def _preset_take(bundle, preset, style=None, settings=None):
    """A control preset's take from the origin: the controller, the control values (F, channels), the
    step results (F,) and the nearest palm to the ball's surface after each step (F,)."""
    curves = load_control_preset(preset)
    values = curves.frames(30, curves.duration)
    c = Controller(bundle, style=style, settings=settings, positions=[[0.0, 0.0, 0.0]])
    results, gaps = [], []
    for v in values:
        r = c.step(DT, v)[0]
        results.append(r)
        gaps.append(np.linalg.norm(c.palms()[0] - r.ball, axis=1).min() - c.settings.ball_radius)
    return c, values, results, np.array(gaps)


def _velocity_rmse(bundle, preset, style, settings=None):
    """Realised against commanded travel velocity (m/s) of a control preset's take."""
    from addon.core.evaluation.harness import commanded
    from addon.core.evaluation.metrics import rmse, smooth_velocity

    c, values, results, _ = _preset_take(bundle, preset, style, settings)
    roots = np.array([r.root for r in results])
    return rmse(smooth_velocity(roots, 30) - commanded(values, c.settings, 30)[1])


@pytest.mark.skipif(not DEFAULT.exists(), reason="needs presets/models/default.npz")
def test_the_loosest_style_keeps_the_walk_within_the_control_check():
    """The issue's check: the velocity error at the largest shipped amplitude at most 1.5x that without
    a style. `loose` (0.75 latent std, blending seeds) on the forward dribble walked 20 % too fast and
    kept walking after the stop (1.5x-1.8x) before its noise followed the control error."""
    bundle = load_bundle(DEFAULT)
    loose = get_style("loose")
    assert _velocity_rmse(bundle, "dribble_forward", loose) <= 1.5 * _velocity_rmse(bundle, "dribble_forward", None)
    # The gate itself, on the network's own root motion (`root_follow` 0: the root following the
    # command takes up part of what the gate does).
    own = ControllerSettings(root_follow=0.0)
    plain = _velocity_rmse(bundle, "dribble_forward", None, own)
    gated = _velocity_rmse(bundle, "dribble_forward", loose, own)
    ungated = _velocity_rmse(bundle, "dribble_forward", loose,
                             ControllerSettings(root_follow=0.0, style_velocity_error=(math.inf, math.inf)))
    assert gated <= 1.5 * plain
    assert ungated > 1.3 * plain and gated < ungated - 0.05


def test_style_noise_blends_to_new_seeds_keeping_the_spread():
    std = np.linspace(0.5, 2.0, 110)
    fixed = StyleNoise(Style("s", 4, 0.5), std)
    first = fixed.sample(DT).copy()
    assert all(np.array_equal(fixed.sample(DT), first) for _ in range(300))
    blending = StyleNoise(get_style("loose"), std)
    samples = np.array([blending.sample(DT) for _ in range(30 * 60)])
    assert not np.array_equal(samples[0], samples[-1])
    assert np.abs(np.diff(samples, axis=0)).max() < 0.5 * std.max()  # blends, never jumps
    spread = samples[::45].std(axis=0) / std
    assert 0.6 < spread.mean() < 1.4


def test_style_presets_and_errors(tmp_path):
    styles = load_styles()
    assert {"steady", "lively", "loose"} <= set(styles)
    assert styles["steady"].amplitude == 0 and styles["lively"].amplitude == 0.5
    assert styles["loose"].amplitude == 0.75 and styles["loose"].blending is not None
    (tmp_path / "lively.json").write_text(json.dumps({"name": "lively", "seed": 42, "amplitude": 0.3}))
    assert load_styles(tmp_path)["lively"].seed == 42  # the user's preset wins
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"name": "bad", "seed": 1, "amplitude": 9}))
    with pytest.raises(CourtsideError, match="amplitude") as info:
        read_style(bad)
    assert "bad.json" in str(info.value)
    bad.write_text('{"name": "bad", "sede": 1}')
    with pytest.raises(CourtsideError, match="sede"):
        read_style(bad)
    with pytest.raises(CourtsideError, match="no style preset named 'nope'"):
        get_style("nope")


# -- the ball -------------------------------------------------------------------------------------------------

def test_a_shot_flies_bounces_and_never_goes_below_the_floor(tiny):
    bundle, skeleton = tiny
    c = settled(bundle, skeleton)
    r = c.settings.ball_radius
    results = [c.step(DT, {"hold": 1.0, "shoot": 1.0 if 10 <= f < 40 else 0.0})[0] for f in range(150)]
    free = np.array([x.ball_free for x in results])
    z = np.array([x.ball[2] for x in results])
    assert free[10 + 36:].all()  # released within the shot window (1.2 s) at the latest
    released = int(np.argmax(free))
    assert z[released:].max() > 2.0 and z.min() >= r - 1e-9
    vz = np.diff(z[released:])
    bounces = np.flatnonzero((vz[:-1] < 0) & (vz[1:] > 0))
    assert len(bounces) >= 1 and z[released + bounces[0] + 1] < r + 0.1
    distance = np.linalg.norm(results[-1].ball[:2] - results[-1].root[:2])
    assert distance > 2.0


def _ball_track(bundle, preset, style=None):
    """A control preset's take: ball centres (F, 3), free flags (F,), nearest palm to the ball's
    surface (F,)."""
    _, _, results, gaps = _preset_take(bundle, preset, style)
    return np.array([r.ball for r in results]), np.array([r.ball_free for r in results]), gaps


@pytest.mark.skipif(not DEFAULT.exists(), reason="needs presets/models/default.npz")
def test_a_shot_leaves_from_the_top_of_the_lift_not_from_a_dribble_push():
    """The hands letting go at the top of an armed shot's lift is the shot. Before, the let-go was
    taken for a dribble push first (the ball dropped 12 cm at 3.8 m/s in one frame) and the shot then
    threw it back up from there; and a push that ended a held ball's fall (showcase, subtle seed 3)
    was thrown up at the window's end from palms 15 cm away: a mid-air reversal."""
    from addon.core.evaluation.metrics import midair_reversals

    bundle = load_bundle(DEFAULT)
    ball, free, _ = _ball_track(bundle, "shot")
    release = int(np.argmax(free))
    assert release > 0 and free[release:release + 15].all()
    assert ball[release - 1, 2] > ball[release - 15:release, 2].max() - 0.05  # let go at the top ...
    assert ball[release, 2] > ball[release - 1, 2] + 0.1  # ... and straight up from there
    ball, _, gap = _ball_track(bundle, "showcase", Style("subtle", 3, 0.25))
    radius = ControllerSettings().ball_radius
    assert len(midair_reversals(ball[:, 2], gap, 30, radius, 0.15)) == 0


@pytest.mark.skipif(not DEFAULT.exists(), reason="needs presets/models/default.npz")
def test_a_ball_gathered_overhead_before_the_press_is_shot_not_dribbled_down():
    """Showcase, lively seed 3: the hold lifts the ball to 1.36 m before shoot is pressed, so it
    rises only 7 cm more (less than shot_lift_m) before the hands let go at the top of the jump.
    That let-go was taken for a dribble push: the ball was thrown down from above the head and came
    back up to the hands, and no shot ever left. A let-go above the neck is the shot."""
    bundle = load_bundle(DEFAULT)
    c, values, results, _ = _preset_take(bundle, "showcase", get_style("lively").with_seed(3))
    ball, free = np.array([r.ball for r in results]), np.array([r.ball_free for r in results])
    press = int(np.argmax(values[:, CHANNEL_NAMES.index("shoot")] > 0.5))
    assert free[press:].any()
    release = press + int(np.argmax(free[press:]))
    assert ball[release, 2] > 1.4 and ball[release + 10, 2] > ball[release, 2] + 0.8  # up, towards the rim
    assert ball[press:release, 2].min() > 1.0  # held up there: never thrown down at the floor


@pytest.mark.skipif(not DEFAULT.exists(), reason="needs presets/models/default.npz")
def test_a_ball_held_above_the_neck_at_the_press_is_shot_at_the_top_of_its_little_lift():
    """Showcase, subtle seed 3: the gather has the ball at 1.32-1.38 m, at and above the neck, when
    shoot is pressed; it rises 6 cm more (less than shot_lift_m), the grip weakens, the ball slips
    down and is pushed at 13.17 s, and the window's end a frame later threw it up from 22 cm below
    the palms (the grid's subtle seed 7: a mid-air reversal). A ball held above the neck has been
    lifted: it leaves at the top, from the hands, and a pushed ball is never shot."""
    bundle = load_bundle(DEFAULT)
    c, values, results, gaps = _preset_take(bundle, "showcase", get_style("subtle").with_seed(3))
    ball, free = np.array([r.ball for r in results]), np.array([r.ball_free for r in results])
    press = int(np.argmax(values[:, CHANNEL_NAMES.index("shoot")] > 0.5))
    assert free[press:press + 30].any()  # within 1 s (before: at the 1.2 s window's end)
    release = press + int(np.argmax(free[press:]))
    assert ball[release - 1, 2] > 1.3 and gaps[release - 1] < 0.05  # from the hands, up there
    assert ball[release + 10, 2] > ball[release, 2] + 0.8  # towards the rim


@pytest.mark.skipif(not DEFAULT.exists(), reason="needs presets/models/default.npz")
def test_a_shot_press_while_the_ball_bounces_loose_throws_nothing():
    """Showcase, lively seed 10: shoot is pressed while the ball bounces 85 cm from both palms (still
    the character's, inside its control radius). The armed shot's lift was read off the bounce and
    the ball, at the top of it, was thrown at the rim from there: it leapt 22 cm a frame in mid-air
    with no hand near. A shot leaves from the hands."""
    bundle = load_bundle(DEFAULT)
    ball, _, gap = _ball_track(bundle, "showcase", get_style("lively").with_seed(10))
    rise = np.diff(ball[:, 2])  # (a leap from falling to 12 cm a frame up, 40 cm above the floor)
    leaps = np.flatnonzero((rise[1:] > 0.12) & (rise[:-1] < 0.0) & (ball[1:-1, 2] > 0.4) & (gap[1:-1] > 0.5))
    assert len(leaps) == 0, leaps / 30


def _hand_on_ball(palm_z: np.ndarray, contact: np.ndarray, beside: float = 0.0, shown_off: float = 0.0):
    """A ball at 0.8 m falling at 1.5 m/s in one palm (the other far away) moving through the heights
    `palm_z` (F,) straight above or below it (or `beside` m to its side) with the predicted hand
    contacts `contact` (F,), the network's ball on that palm, through the ball stage's held-ball
    step; the palm shown where the network has it, or `shown_off` m farther out (the arm's IK not
    there yet): the ball's heights (F,)."""
    from types import SimpleNamespace

    from addon.core.contacts import CONTACT_BONES
    from addon.core.runtime import ball_physics as bp
    from addon.core.runtime.state import CharacterState

    s = ControllerSettings()
    st = CharacterState.start(1, 1, 1, len(CONTACT_BONES), 5)
    st.traj[0, :, bp.TRAJ_DIRECTION] = [1.0, 0.0]
    st.ball_pos[0], st.ball_vel[0] = [0.3, 0.0, 0.8], [0.0, 0.0, -1.5]
    st.hand_weight[0], st.dribble_top[0] = 1.0, 0.9
    heights = []
    for z, c in zip(palm_z, contact):
        palms = np.array([[0.3, 0.8, 0.5], [0.3 + beside, 0.0, z]])
        if beside:
            on_palm = palms[1] - [np.sign(beside) * (s.ball_radius + 0.01), 0.0, 0.0]
        else:
            on_palm = palms[1] - np.sign(z - st.ball_pos[0, 2]) * np.array([0.0, 0.0, s.ball_radius + 0.01])
        st.contacts[0, bp.HAND_CONTACTS] = [0.0, c]
        st.palms_shown[0] = palms + [0.0, -shown_off, 0.0]
        frame = SimpleNamespace(net=np.array([True]), net_pos=on_palm[None], net_vel=np.zeros((1, 3)),
                                palms=palms[None], facing=np.array([[1.0, 0.0]]), neck_z=None, legs=None)
        bp._carry(st, s, frame, 0, 0, None)
        heights.append(st.ball_pos[0, 2])
    return np.array(heights)


def test_a_palm_on_top_that_lets_go_and_takes_the_ball_back_has_pushed_it():
    """A hand on top of a ball it pushes down lets go (its contact fading to 0.25 and the palm lifting
    15 cm off the ball) and then takes it back on the way down (contact rising again): it pulled
    the ball back up from above, a mid-air yo-yo (lmp70 turn subtle 2, docs/evaluation.md "Session
    14"). A palm on top cannot lift a ball: it has pushed it, and no hand takes the pushed ball
    before it has bounced. A palm under the ball, or two palms, still lift it."""
    from addon.core.runtime.ball_physics import lifts

    s = ControllerSettings()
    r = s.ball_radius
    # the palm goes down with the ball, stops, lets go and comes back up: 1.5 m/s down .. 0.6 up
    palm = 0.8 + r + 0.01 + np.cumsum([-0.05, -0.05, -0.05, -0.02, 0.0, 0.0, 0.01, 0.02, 0.02, 0.02, 0.02])
    contact = np.array([0.9, 0.9, 0.9, 0.35, 0.25, 0.2, 0.2, 0.25, 0.35, 0.45, 0.55])
    heights = _hand_on_ball(palm, contact)
    low = int(np.argmin(heights))
    assert np.all(np.diff(heights[:low + 1]) < 0.0) and heights[low] < r + 0.06, heights  # to the floor
    # (before: it turned at 0.53 m and went back up with the palm)
    under = _hand_on_ball(palm - 2 * (r + 0.01), contact)  # the same hand under the ball lifts it
    assert under[-1] > under.min() + 0.03
    ball, palms = np.array([0.0, 0.0, 0.6]), np.array([[0.3, 0.0, 0.6], [0.0, 0.0, 0.6 + 0.9 * r]])
    assert not lifts(s, palms, np.array([0.0, 0.9]), ball) and not lifts(s, palms, np.array([0.01, 0.9]), ball)
    assert lifts(s, palms, np.array([0.9, 0.0]), ball)  # the one beside it holds
    assert lifts(s, palms, np.array([0.1, 0.9]), ball)  # pressed between two palms


def test_a_falling_ball_turns_back_up_only_at_a_palm_shown_at_it():
    """A hand taking the falling ball over from the side (its grip growing, the palm 15-25 cm off
    the ball and the arm's IK not there yet) drew it back up in mid-air (default, turn `loose` 9
    and `subtle` 4: the ball stopped at 0.3-0.5 m). It falls on until the palm is shown at it;
    a palm shown at it still catches and lifts it."""
    r = ControllerSettings().ball_radius
    # the palm beside the ball at its height, the network's ball on it, the hand predicting contact
    palm = 0.8 - np.cumsum([0.05, 0.05, 0.05, 0.04, 0.03, 0.02, 0.01, 0.0])
    contact = np.full(len(palm), 0.9)
    off = _hand_on_ball(palm, contact, beside=r + 0.01, shown_off=0.18)
    low = int(np.argmin(off))
    assert np.all(np.diff(off[:low + 1]) < 0.0) and off[low] < r + 0.06, off  # to the floor (before: back up)
    at = _hand_on_ball(palm, contact, beside=r + 0.01)
    assert at[-1] > off[-1] + 0.05 and np.diff(at)[-1] >= -0.011  # caught: the hand's 1 cm a frame


@pytest.mark.skipif(not DEFAULT.exists(), reason="needs presets/models/default.npz")
def test_a_gather_that_slips_is_dribbled_back_up_and_shot():
    """Showcase, lively seed 5: the ball, held in two weak hands at 1.27 m when shoot is pressed,
    slips down; the grip falling under 0.2 on a falling ball is a dribble push, which ended the
    armed shot: no shot left. The press stays armed through a push (a shot leaves only from the
    hands), and the ball comes back up and is shot within the window, from the hands."""
    bundle = load_bundle(DEFAULT)
    c, values, results, gaps = _preset_take(bundle, "showcase", get_style("lively").with_seed(5))
    ball, free = np.array([r.ball for r in results]), np.array([r.ball_free for r in results])
    press = int(np.argmax(values[:, CHANNEL_NAMES.index("shoot")] > 0.5))
    assert free[press:press + 37].any()  # within the 1.2 s window
    release = press + int(np.argmax(free[press:]))
    assert gaps[release - 1] < 0.2 and ball[release + 10, 2] > ball[release, 2] + 0.8  # from the hands, up


def test_a_press_during_a_dribble_picks_the_ball_up_and_shoots():
    """Showcase `subtle` seed 4 (the 8-seed grid): the last push before the press comes back up to
    0.84 m while the network already holds its hands at 1.2 m for the gather, 37-48 cm above it.
    With the dribble's reach (`hand_reach_m` 0.55, the arm's IK 0.4 m) the ball bounced on in front
    and no shot left; an armed press that finds the ball out of the hands and below them picks it
    up (`shot_reach_m`, `shot_ik_max_m`, until the hands hold it) and the shot leaves from the
    hands, up towards the rim. A gather already in the hands (the README demo's take, `subtle`
    seed 1) is shot as before, on the same frame."""
    bundle = load_bundle(DEFAULT)
    dribble = ControllerSettings(shot_reach_m=ControllerSettings.hand_reach_m,
                                 shot_ik_max_m=ControllerSettings.hand_ik_max_m)

    def shot(seed, settings=None):
        c, values, results, gaps = _preset_take(bundle, "showcase", get_style("subtle").with_seed(seed), settings)
        ball, free = np.array([r.ball for r in results]), np.array([r.ball_free for r in results])
        press = int(np.argmax(values[:, CHANNEL_NAMES.index("shoot")] > 0.5))
        window = free[press:press + 37]
        release = press + int(np.argmax(window)) if window.any() else None
        return release, ball, gaps

    release, ball, gaps = shot(4)
    assert release is not None
    assert gaps[release - 1] < 0.2 and ball[release + 10, 2] > ball[release, 2] + 0.8  # from the hands, up
    assert shot(4, dribble)[0] is None  # what it did
    assert shot(1)[0] == shot(1, dribble)[0] is not None


def test_ball_is_pushed_out_of_the_torso(tiny):
    bundle, skeleton = tiny
    c = settled(bundle, skeleton)
    c.step(DT)
    hips, neck = c.state.g_pos[0, 0], c.state.g_pos[0, c.rig.neck]
    c.state.ball_pos[0] = 0.5 * (hips + neck)  # inside the body
    push_out_of_torso(c.state, c.rig, c.settings, c.shared_ball)
    axis = (neck - hips) / np.linalg.norm(neck - hips)
    d = c.state.ball_pos[0] - hips
    assert np.linalg.norm(d - np.dot(d, axis) * axis) == pytest.approx(c.settings.torso_radius + c.settings.ball_radius)


# -- feet --------------------------------------------------------------------------------------------------------

def test_two_bone_ik_reaches_the_target_and_keeps_bone_lengths():
    rng = np.random.default_rng(3)
    a = np.zeros((200, 3))
    b = rng.normal(size=(200, 3)) * 0.1 + [0, 0, -0.45]
    c = b + rng.normal(size=(200, 3)) * 0.1 + [0, 0, -0.42]
    l1, l2 = np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1)
    direction = rng.normal(size=(200, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    target = a + direction * rng.uniform(0.3, 0.95, size=(200, 1)) * (l1 + l2)[:, None]
    target = np.maximum(target, np.abs(l1 - l2)[:, None] * direction + 1e-3)  # reachable
    knee, hip = two_bone_ik(a, b, c, target, np.tile([0.0, -1.0, 0.0], (200, 1)))
    new_b = a + quat.rotate(hip, b - a)
    new_c = new_b + quat.rotate(quat.multiply(hip, knee), c - b)
    reachable = np.linalg.norm(target - a, axis=1) > np.abs(l1 - l2) + 1e-3
    assert np.abs(new_c - target)[reachable].max() < 1e-6
    np.testing.assert_allclose(np.linalg.norm(new_b - a, axis=1), l1, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(new_c - new_b, axis=1), l2, atol=1e-9)
    g = np.tile(quat.identity(), (200, 3, 1))
    apply_two_bone(g, 0, 1, knee, hip)
    assert quat.angle_between(g[:, 1], quat.multiply(hip, knee)).max() < 1e-6


def test_foot_locking_holds_planted_feet_still(default):
    """Where a lock holds a foot (fully), its toe moves less than half as fast as the network's own
    toe does in the same frames (the IK does not feed back into the network, so the runs without
    and with it are the same motion). The skating measure with a fixed 2.5 cm floor is printed, not
    asserted: it gives no weight to the network's toes hovering 4 cm up, so planting them on the
    floor raises it (docs/evaluation.md, "Runtime fixes")."""
    bundle, skeleton = default
    moves = [lambda f: {"move_x": 1.0 if f > 30 else 0.0, "turn": 0.15 if f > 120 else 0.0},
             lambda f: {"move_x": 0.5, "dribble_y": 0.8 if (f // 45) % 2 else -0.8},
             lambda f: {"move_x": 0.7, "turn": 0.33 if 60 < f < 150 else 0.0}]
    held, free, skating = [], [], {False: 0.0, True: 0.0}
    for move in moves:
        feet, holds = {}, None
        for ik in (False, True):
            c = settled(bundle, skeleton, settings=ControllerSettings(foot_ik=ik))
            rows, weights = [], []
            for f in range(240):
                rows.append(c.step(DT, move(f))[0].feet)
                weights.append(c.state.lock_weight[0] * c.state.locked[0])
            feet[ik] = np.array(rows)
            skating[ik] += foot_skating(feet[ik]) / len(moves)
            if ik:
                holds = np.array(weights)[1:] >= 1.0
        speed = {ik: np.linalg.norm(np.diff(feet[ik][..., :2], axis=0), axis=-1) / DT for ik in feet}
        held.append(speed[True][holds])
        free.append(speed[False][holds])
    held, free = np.concatenate(held), np.concatenate(free)
    print(f"toe speed where locked {held.mean():.3f} m/s, the network's own there {free.mean():.3f} m/s; "
          f"skating (2.5 cm floor) without IK {skating[False]:.3f}, with {skating[True]:.3f} m/s")
    assert len(held) > 300
    assert held.mean() < 0.5 * free.mean()


def test_responsiveness_of_the_default_network(default):
    bundle, skeleton = default
    result = responsiveness(bundle, skeleton)
    for name, r in result.items():
        print(name, {k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()})
        assert r["t90"] is not None and r["t90"] < 2.0, (name, r)
    for name in ("forward", "backward", "sidestep"):
        assert result[name]["final"] > 0.6 * result[name]["target"], name
        assert result[name]["drift_deg"] < 20, name


def test_the_root_closes_root_follow_of_its_gap_to_the_command(default):
    """One frame from the same state: the root's step is the network's (faded with its Stand) plus
    root_follow x that fade x (commanded - the network's velocity) x 1/30 s; the trajectory's current
    velocity moves by the same; 0 leaves the network's root motion."""
    import copy

    from addon.core.runtime.encode import CONTROL, NOW
    from addon.core.runtime.trajectory import STAND

    bundle, skeleton = default
    c = Controller(bundle, skeleton, positions=[[0.0, 0.0, 0.0]], settings=ControllerSettings(root_follow=0.0))
    for _ in range(20):  # from standing into the start, where the network is slower than the stick
        c.step(FRAME_S, {"move_x": 0.8})
    free, follows = copy.deepcopy(c), copy.deepcopy(c)
    follows.settings = ControllerSettings(root_follow=0.6)
    before = c.state.root_pos[0, :2].copy()
    free.step(FRAME_S, {"move_x": 0.8})
    follows.step(FRAME_S, {"move_x": 0.8})
    network = (free.state.root_pos[0, :2] - before) / FRAME_S
    stand = float(np.clip(free.state.actions[0, STAND], 0.0, 1.0))
    fade = 1.0 - np.clip((stand - 0.5) / 0.5, 0.0, 1.0)
    target = free.state.target_velocity[0]
    assert np.linalg.norm(target - network) > 0.1 and fade > 0.5  # a gap to close, and moving
    want = network + 0.6 * fade * (target - network)
    np.testing.assert_allclose((follows.state.root_pos[0, :2] - before) / FRAME_S, want, atol=1e-9)
    np.testing.assert_allclose(follows.state.traj[0, NOW, CONTROL.velocity] - free.state.traj[0, NOW, CONTROL.velocity],
                               want - network, atol=1e-9)


def test_root_follow_makes_the_move_steps_of_the_response_check(default):
    """The evaluation's move step check (90 % within 0.6 s) on the response moves: with the shipped
    root_follow the starts forward, back and sideways and the stop make it; the network's own root
    motion (0) starts forward in 0.8 s, its first stride at 75-80 % of the speed."""
    bundle, skeleton = default
    shipped = responsiveness(bundle, skeleton, moves=("forward", "backward", "sidestep", "stop"))
    for name in ("forward", "backward", "sidestep"):
        assert shipped[name]["t90_target"] is not None and shipped[name]["t90_target"] < 0.6, (name, shipped[name])
        assert abs(shipped[name]["final"] - shipped[name]["target"]) < 0.2 * shipped[name]["target"], name
    assert shipped["stop"]["t90"] < 0.6
    own = responsiveness(bundle, skeleton, settings=ControllerSettings(root_follow=0.0), moves=("forward",))
    assert own["forward"]["t90_target"] > 0.6


# -- control presets ----------------------------------------------------------------------------------------------

def test_control_curves_interpolate_hold_and_step(tmp_path):
    curves = curves_from_json({"name": "t", "keys": [
        {"time": 0.0, "move_x": 0.0}, {"time": 1.0, "move_x": 1.0, "shoot": 0.0},
        {"time": 2.0, "shoot": 0.0}, {"time": 2.0, "shoot": 1.0}, {"time": 3.0, "move_x": 0.5}]})
    assert curves.duration == 3.0
    assert curves.sample(0.5)["move_x"] == pytest.approx(0.5)
    assert curves.sample(2.0)["move_x"] == pytest.approx(0.75)
    assert curves.sample(10.0)["move_x"] == 0.5 and curves.sample(0.0)["shoot"] == 0.0
    assert curves.sample(1.999)["shoot"] == 0.0 and curves.sample(2.001)["shoot"] == 1.0
    assert curves.sample(1.0)["dribble_height"] == 0.5  # never keyed: neutral
    frames = curves.frames(30.0)
    assert frames.shape == (90, len(CHANNEL_NAMES))


@pytest.mark.parametrize("data, match", [
    ({"keys": [{"time": 0, "mvoe_x": 1}]}, r"keys\[0\]: unknown control 'mvoe_x'"),
    ({"keys": [{"time": 0, "move_x": 2}]}, r"keys\[0\].move_x = 2 is outside \[-1, 1\]"),
    ({"keys": [{"time": 1, "move_x": 0}, {"time": 0.5, "move_x": 1}]}, r"keys\[1\].time 0.5 is earlier"),
    ({"keys": [{"move_x": 0}]}, r"keys\[0\].time must be a number"),
    ({"keys": [{"time": 0, "shoot": "yes"}]}, r"keys\[0\].shoot must be a number"),
    ({"keys": []}, "'keys' must be a non-empty list"),
    ({"keys": [{"time": 0, "move_x": 0}], "speed": 3}, "unknown top-level key"),
])
def test_control_preset_errors_name_the_file_and_key(tmp_path, data, match):
    path = tmp_path / "broken.json"
    path.write_text(json.dumps(data))
    with pytest.raises(CourtsideError, match=match) as info:
        read_control_preset(path)
    assert str(path) in str(info.value)


def test_invalid_json_names_the_line(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{"keys": [\n {"time": 0,}\n]}')
    with pytest.raises(CourtsideError, match=r"broken.json:2: invalid JSON"):
        read_control_preset(path)


def test_shipped_control_presets():
    presets = control_presets()
    assert {"dribble_forward", "crossover", "turn", "stop", "shot", "showcase"} <= set(presets)
    for name in presets:
        load_control_preset(name)
    show = load_control_preset("showcase")
    values = show.frames(30.0)
    column = {name: values[:, k] for k, name in enumerate(CHANNEL_NAMES)}
    assert show.duration >= 10.0
    assert column["move_x"].max() > 0.5  # dribbling forward
    assert column["dribble_y"].min() < -0.5 and column["dribble_y"].max() > 0.5  # a crossover
    assert np.degrees(np.sum(column["turn"]) * 2 * np.pi / 30) > 90  # a turn
    assert column["shoot"].max() == 1.0  # a shot


# -- courtside synthesize -------------------------------------------------------------------------------------------

def synthesize_cli(*argv) -> int:
    from courtside.commands import synthesize

    parser = argparse.ArgumentParser()
    synthesize.add_arguments(parser)
    return synthesize.run(parser.parse_args([str(a) for a in argv]))


@pytest.mark.blender  # runs Blender (bpy or its blender_ext.py)
def test_synthesize_writes_a_bvh_that_core_and_blender_read(tiny, tmp_path, cmu):
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from _blender_subprocess import run_bpy_script

    bundle, _ = tiny
    out = tmp_path / "cross.bvh"
    args = ["--controls", "crossover", "--model", bundle.path, "--skeleton", cmu / "06_02.bvh", "--seconds", "3",
            "--style", "lively", "--out", out, "--quiet"]
    assert synthesize_cli(*args) == 0
    first = out.read_bytes()
    assert synthesize_cli(*args) == 0
    assert out.read_bytes() == first  # deterministic for a seed
    clip = load_clip(out, use_sidecar=False)
    assert clip.frames == 90 and clip.fps == 30.0 and clip.ball_source == "joint:Ball"
    assert clip.skeleton.names == load_clip(cmu / "06_02.bvh").skeleton.names
    assert clip.unit_name == "m" and np.isfinite(clip.ball).all()
    assert clip.ball[:, 2].min() >= 0.12 - 1e-5
    # What Blender's own importer makes of it: an armature with a Ball bone, at the same place.
    run = run_bpy_script('''
import bpy
def load():
    result = bpy.ops.import_anim.bvh(filepath=sys.argv[1], rotate_mode='QUATERNION', frame_start=1,
                                     use_fps_scale=False)
    obj = bpy.context.object
    balls = []
    for frame in (1, 46, 90):
        bpy.context.scene.frame_set(frame)
        balls.append(list(obj.matrix_world @ obj.pose.bones["Ball"].head))
    return {"result": sorted(result), "bones": [b.name for b in obj.data.bones], "balls": balls}
step("load", load)
emit()
''', tmp_path / "blender", str(out))
    loaded = run.value("load")
    assert loaded["result"] == ["FINISHED"] and loaded["bones"][-1] == "Ball" and len(loaded["bones"]) == 32
    np.testing.assert_allclose(loaded["balls"], clip.ball[[0, 45, 89]], atol=1e-4)


def test_synthesize_errors(tiny, tmp_path, capsys):
    bundle, _ = tiny
    assert synthesize_cli("--controls", "nope", "--model", bundle.path, "--out", tmp_path / "x.bvh") == 1
    assert "no control preset named 'nope'" in capsys.readouterr().err
    assert synthesize_cli("--controls", "shot", "--model", tmp_path / "missing.npz", "--out", tmp_path / "x.bvh") == 1
    assert "no such model bundle" in capsys.readouterr().err
    assert synthesize_cli("--controls", "shot", "--style", "lively", "--seed", "3", "--out", tmp_path / "x.bvh") == 2
    for bad in ("1.5", "-0.1", "nan"):
        assert synthesize_cli("--controls", "shot", "--model", bundle.path, "--root-follow", bad,
                              "--out", tmp_path / "x.bvh") == 2
        assert "--root-follow must be in [0, 1]" in capsys.readouterr().err
    assert not (tmp_path / "x.bvh").exists()


# -- spin ---------------------------------------------------------------------------------------------------------

def _spin_run(bundle, skeleton, move_x, spin, before=45, after=45):
    """`before` frames of move_x, then spin pressed for one frame (a released spin finishes its
    revolution): the facing turned (degrees, unwrapped), root positions and toe tips after the press."""
    c = settled(bundle, skeleton)
    for _ in range(before):
        r = c.step(DT, {"move_x": move_x})[0]
    yaws, roots, feet = [math.atan2(r.facing[1], r.facing[0])], [r.root[:2]], [r.feet]
    locked = c.state.locked[0].copy()
    for f in range(after):
        r = c.step(DT, {"move_x": move_x, "spin": spin if f == 0 else 0.0})[0]
        yaws.append(math.atan2(r.facing[1], r.facing[0]))
        roots.append(r.root[:2])
        feet.append(r.feet)
    turned = np.degrees(np.unwrap(yaws) - yaws[0])
    return turned, np.array(roots), np.array(feet), locked


def test_a_spin_turns_the_character_round_quickly_keeping_its_trajectory(default):
    """spin drives the root's facing (540 deg/s, ramped over 0.1 s): a full turn within 1.5 s of the
    press, standing (pivoting on the planted left foot for a left spin) and walking forward (the
    travel direction kept in the world); the network's own facing takes over again afterwards."""
    bundle, skeleton = default
    for spin in (1.0, -1.0):
        turned, roots, feet, locked = _spin_run(bundle, skeleton, 0.0, spin)
        done = np.flatnonzero(np.abs(turned) >= 355.0)
        assert len(done) and done[0] / 30 <= 1.5, (spin, np.abs(turned).max())
        assert abs(abs(turned[-1]) - 360.0) < 10.0, turned[-1]  # one revolution, then it stops
        assert np.abs(roots - roots[0]).max() < 0.35  # round the pivot foot, back where it was
        end = done[0] + 1
        side = 0 if spin > 0 else 1
        assert locked[side]  # standing: both feet planted, the spin's side is the pivot ...
        slide = np.linalg.norm(np.diff(feet[:end, side, :2], axis=0), axis=-1).sum()
        assert slide < 0.05, slide  # ... and stays planted
        assert feet[5:end - 5, 1 - side, 2].min() > feet[0, 1 - side, 2] + 0.02  # the other swings round, lifted
        print(f"standing spin {spin:+.0f}: 355 deg after {done[0] / 30:.2f} s, final {turned[-1]:.1f} deg")
    turned, roots, feet, _ = _spin_run(bundle, skeleton, 1.0, 1.0)
    done = np.flatnonzero(turned >= 355.0)
    assert len(done) and done[0] / 30 <= 1.5, turned.max()
    velocity = np.diff(roots, axis=0) * 30
    smooth = np.stack([np.convolve(velocity[:, k], np.ones(6) / 6, mode="valid") for k in range(2)], axis=-1)
    window = smooth[:done[0] + 15]  # the spin and half a second after it
    direction = np.degrees(np.arctan2(window[:, 1], window[:, 0]))
    speed = np.linalg.norm(window, axis=-1)
    print(f"walking spin: 355 deg after {done[0] / 30:.2f} s, travel direction drift {np.abs(direction).max():.1f} "
          f"deg, speed {speed.min():.2f}..{speed.max():.2f} m/s, skating {foot_skating(feet[:done[0] + 1]):.3f} m/s")
    assert np.abs(direction).max() < 20.0
    assert speed.min() > 1.0


# -- one shared ball ----------------------------------------------------------------------------------------------

def _duel(bundle, skeleton, gap, frames, steal_from=None, controls_a=None):
    """A (owner) at the origin facing +x and B `gap` m ahead facing A; B presses steal from frame
    `steal_from`. Returns the controller and per frame: owner, ball, and the ball's clearance from
    the floor and from both torsos."""
    c = Controller(bundle, skeleton, characters=2, positions=[[0.0, 0.0], [gap, 0.0]], yaws=[0.0, math.pi],
                   shared_ball=True)
    s = c.settings
    owners, balls, clear = [], [], []
    for f in range(frames):
        steal = steal_from is not None and f >= steal_from
        a, b = c.step(DT, [controls_a or {}, {"steal": 1.0 if steal else 0.0}])
        assert np.array_equal(a.ball, b.ball) and a.owner == b.owner and a.ball_free == b.ball_free
        assert a.has_ball == (a.owner == 0) and b.has_ball == (b.owner == 1)
        owners.append(-1 if a.owner is None else a.owner)
        balls.append(a.ball)
        gaps = [a.ball[2] - s.ball_radius]
        for r in (a, b):
            p, q = r.positions[c.root_joint], r.positions[c.rig.neck]
            t = np.clip(np.dot(r.ball - p, q - p) / np.dot(q - p, q - p), 0, 1)
            gaps.append(np.linalg.norm(r.ball - (p + t * (q - p))) - s.torso_radius - s.ball_radius)
        clear.append(min(gaps))
    return c, np.array(owners), np.array(balls), np.array(clear)


def test_shared_ball_a_defender_steals_it_with_hand_ik(default):
    bundle, skeleton = default
    c, owners, balls, clear = _duel(bundle, skeleton, 0.8, 75, steal_from=15)
    assert (owners[:15] == 0).all()  # A dribbles
    taken = np.flatnonzero(owners == 1)
    assert len(taken), "B never got the ball"
    steal_frames = taken[0] - 15 + 1  # simulated 30 Hz frames, not wall-clock time
    print(f"steal at 0.8 m: B owns the ball {steal_frames / 30:.2f} s after pressing steal")
    assert steal_frames <= 30
    assert (owners[taken[0]:] == 1).all()  # B keeps it (A cannot take it back: it does not steal)
    assert clear.min() > -1e-6  # never below the floor, never inside a torso
    assert np.abs(np.diff(balls, axis=0)).max() < 0.5  # no jump when it changes hands
    assert c.state.steal_weight[1] == 0.0  # the owner's arm is the network's again


def test_shared_ball_without_a_steal_or_out_of_reach_nothing_changes(default):
    bundle, skeleton = default
    _, owners, _, clear = _duel(bundle, skeleton, 0.8, 150)
    assert (owners == 0).all() and clear.min() > -1e-6  # A keeps its dribble for 5 s
    far, owners, balls, _ = _duel(bundle, skeleton, 3.0, 45, steal_from=5)
    assert (owners == 0).all() and far.state.steal_weight.max() == 0.0
    _, _, plain, _ = _duel(bundle, skeleton, 3.0, 45)
    np.testing.assert_array_equal(balls, plain)  # a steal out of reach changes nothing at all


def test_shared_ball_shots_free_the_ball_for_everyone(tiny):
    bundle, skeleton = tiny
    c = Controller(bundle, skeleton, characters=2, positions=[[0.0, 0.0], [0.0, 3.0]], shared_ball=True)
    assert c.owner == 0
    # (pressed once the tiny network's hands have the ball: in the first frames they are 23 cm off it
    # and it falls out of them into a dribble; the shot leaves within the 1.2 s window)
    results = [c.step(DT, [{"hold": 1.0, "shoot": 1.0 if 15 <= f < 40 else 0.0}, {}]) for f in range(90)]
    assert results[-1][0].owner is None and results[-1][1].owner is None
    assert all(r[0].ball_free and not r[0].has_ball for r in results[-20:])
    assert min(r[0].ball[2] for r in results) >= c.settings.ball_radius - 1e-9
    alone = settled(bundle, skeleton).step(DT)[0]  # without a shared ball: its own ball, as before
    assert alone.owner == 0 and alone.has_ball
    with pytest.raises(ValueError, match="owner"):
        Controller(bundle, skeleton, characters=2, shared_ball=True, owner=2)


# -- the start frame ------------------------------------------------------------------------------------

def test_the_bundle_starts_from_a_standing_one_hand_dribble(tiny):
    """The exporter stores a real frame of the training data (not the mean row, whose hands sit either
    side of the ball): the ball under control near the top of a bounce, one hand on it, standing."""
    from addon.core.features import BALL_KEYS, BALL_PER_KEY, CONTROL_PER_KEY, KEYS, PAST_KEYS
    from addon.core.runtime.encode import CONTROL
    from training.data import load_dataset
    from training.export import START_BALL_HEIGHT, START_BALL_SPEED_Z, START_SPEED

    bundle, _ = tiny
    assert bundle.has_start
    data = load_dataset(bundle.path.parent / "dataset.npz")
    start = bundle.metadata["start"]
    row = start["row"]
    assert start["clip"] in ("06_02", "06_03") and not data.validation[row]
    np.testing.assert_array_equal(bundle["start.x"], data.X[row])
    np.testing.assert_array_equal(bundle["start.g"], data.G[row])
    L, x = data.layout, data.X[row]
    ball = x[L.input("ball")].reshape(BALL_KEYS, BALL_PER_KEY)[-1]
    w = ball[0]
    assert w > 0.5 and ball[3] / w > START_BALL_HEIGHT and abs(ball[6] / w) < START_BALL_SPEED_Z
    hands = x[L.input("contacts")].reshape(BALL_KEYS, -1)[-1][[2, 3]]
    assert (hands > 0.5).sum() == 1
    control = x[L.input("control")].reshape(KEYS, CONTROL_PER_KEY)[PAST_KEYS]
    assert np.linalg.norm(control[CONTROL.velocity]) < START_SPEED


def test_reset_puts_the_ball_where_the_start_frame_has_it(tiny, tmp_path):
    """Without warm-up the first state is the start frame's: the ball in its hand, 0.7 m+ up; a bundle
    without a start frame starts from the mean row as before."""
    from addon.core.bundle import save_bundle
    from addon.core.runtime.encode import Encoder

    bundle, skeleton = tiny
    c = settled(bundle, skeleton, settings=ControllerSettings(warmup_s=0.0))
    keys = Encoder(bundle.layout).read_inputs(bundle["start.x"][None].astype(float), bundle["start.g"][None],
                                              np.array([[1.0, 0.0]]), np.zeros((1, 3)))
    np.testing.assert_allclose(c.state.ball_pos[0], keys.ball_position[0, -1], atol=1e-6)
    assert c.state.ball_pos[0, 2] > 0.7 and not c.state.ball_free[0]
    weights = {k: v for k, v in bundle.weights.items() if not k.startswith("start.")}
    save_bundle(tmp_path / "mean.npz", weights, bundle.metadata)
    mean = load_bundle(tmp_path / "mean.npz")
    assert not mean.has_start
    m = settled(mean, skeleton, settings=ControllerSettings(warmup_s=0.0))
    keys = Encoder(mean.layout).read_inputs(mean["norm.x_mean"][None].astype(float), mean["norm.g_mean"][None],
                                            np.array([[1.0, 0.0]]), np.zeros((1, 3)))
    np.testing.assert_allclose(m.state.ball_pos[0], keys.ball_position[0, -1], atol=1e-6)


@pytest.mark.parametrize("damage", ["shape", "alone", "nan"])
def test_a_broken_start_frame_is_refused(tiny, tmp_path, damage):
    from addon.core.bundle import save_bundle

    bundle, _ = tiny
    weights = dict(bundle.weights)
    if damage == "shape":
        weights["start.x"] = weights["start.x"][:-1]
    elif damage == "alone":
        del weights["start.g"]
    path = tmp_path / "b.npz"
    if damage == "nan":
        weights["start.x"] = weights["start.x"].copy()
        weights["start.x"][3] = np.nan
        save_bundle(path, weights, bundle.metadata)
        with pytest.raises(CourtsideError, match="start.x.*NaN"):
            load_bundle(path)
        return
    with pytest.raises(CourtsideError, match="start"):
        save_bundle(path, weights, bundle.metadata)


def test_an_older_bundle_gets_the_start_frame_the_exporter_would_give(tiny, tmp_path, capsys):
    """`python -m training.start_frame` on a bundle without one: the same arrays as the export's,
    the weights untouched; a dataset of another layout is refused and the bundle left as it was."""
    from addon.core.bundle import save_bundle
    from training.start_frame import main

    bundle, _ = tiny
    old = tmp_path / "old.npz"
    save_bundle(old, {k: v for k, v in bundle.weights.items() if not k.startswith("start.")},
                {k: v for k, v in bundle.metadata.items() if k != "start"})
    dataset = bundle.path.parent / "dataset.npz"
    assert main([str(old), str(dataset)]) == 0
    assert "from its own training dataset" in capsys.readouterr().out
    new = load_bundle(old)
    assert new.metadata["start"] == bundle.metadata["start"]
    for key, value in bundle.weights.items():
        np.testing.assert_array_equal(new[key], value, err_msg=key)
    other = tmp_path / "other.npz"
    from training.data import save_dataset
    from tests.test_training import synthetic
    save_dataset(other, *synthetic())
    before = old.read_bytes()
    assert main([str(old), str(other)]) == 1
    assert "layout mismatch" in capsys.readouterr().err and old.read_bytes() == before
