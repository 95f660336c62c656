"""Bad numbers at the controller's boundary, and a non-finite state: the character stays finite.

Every control channel gets NaN, +inf, -inf and 1e308 (for one step, and held for a second) and
then ordinary controls. The run must equal, bit for bit, the same run with the values a
sanitiser should have made of them (NaN: the channel's neutral value; the rest: the channel's end),
so the character is back on its normal motion once the controls are. A state poisoned from the
outside (or a network that gives NaN) is restored and counted. Uses the shipped default network.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from addon.core.bundle import Bundle, load_bundle
from addon.core.runtime.channels import CHANNELS
from addon.core.control_mapping import Controls
from addon.core.runtime.channels import CHANNEL_NAMES, MAX_STEP_S, sanitise_controls
from addon.core.runtime.controller import Controller
from addon.core.runtime.network import Runtime

REPO = Path(__file__).resolve().parents[1]
DEFAULT = REPO / "presets" / "models" / "default.npz"
DT = 1.0 / 30.0
BAD = (math.nan, math.inf, -math.inf, 1e308)
NORMAL = {"move_x": 0.6, "dribble_y": 0.5}


@pytest.fixture(scope="module")
def bundle():
    return load_bundle(DEFAULT)


def expected_value(channel: str, value: float) -> float:
    """What the sanitiser must make of `value` (written out per case, independently of the code)."""
    low, high, neutral = CHANNELS[channel]
    if math.isnan(value):
        return neutral
    return high if value > high else low if value < low else value


def finite(result) -> bool:
    return all(np.isfinite(a).all() for a in (result.rotations, result.positions, result.ball, result.root,
                                              result.root_translation, result.phases, result.contacts))


def test_sanitise_controls_against_the_channel_table():
    rng = np.random.default_rng(0)
    low = np.array([CHANNELS[c][0] for c in CHANNEL_NAMES])
    high = np.array([CHANNELS[c][1] for c in CHANNEL_NAMES])
    inside = low + rng.random((200, len(CHANNEL_NAMES))) * (high - low)
    inside[0], inside[1] = low, high
    inside[2, :2] = -0.0
    out = sanitise_controls(inside)
    assert out.tobytes() == inside.tobytes()  # in range: bit for bit (signed zeros too)
    for k, channel in enumerate(CHANNEL_NAMES):
        for value in BAD + (-1e308, 2.0, -2.0, 0.25):
            row = np.array([[CHANNELS[c][2] for c in CHANNEL_NAMES]])
            row[0, k] = value
            got = sanitise_controls(row)
            assert got[0, k] == expected_value(channel, value), (channel, value)
            assert np.delete(got[0], k).tolist() == np.delete(row[0], k).tolist()


def _run(bundle, bad_controls, bad_steps, normal_steps):
    """One character per entry of `bad_controls`, all in one batch; every result of every frame."""
    n = len(bad_controls)
    c = Controller(bundle, characters=n, positions=[[0.0, 2.0 * i, 0.0] for i in range(n)])
    frames = [c.step(DT, bad_controls) for _ in range(bad_steps)]
    frames += [c.step(DT, [NORMAL] * n) for _ in range(normal_steps)]
    return c, frames


@pytest.mark.parametrize("bad_steps", [1, 30], ids=["one step", "one second"])
def test_nan_and_inf_in_every_channel_give_the_sanitised_motion(bundle, bad_steps):
    cases = [(channel, value) for channel in CHANNEL_NAMES for value in BAD]
    bad = [dict(NORMAL, **{channel: value}) for channel, value in cases]
    clean = [dict(NORMAL, **{channel: expected_value(channel, value)}) for channel, value in cases]
    controller, got = _run(bundle, bad, bad_steps, 30)
    _, want = _run(bundle, clean, bad_steps, 30)
    for frame, (g, w) in enumerate(zip(got, want)):
        for i, (a, b) in enumerate(zip(g, w)):
            assert finite(a), (cases[i], frame)
            for name in ("rotations", "positions", "ball", "root", "contacts", "phases", "actions"):
                assert np.array_equal(getattr(a, name), getattr(b, name)), (cases[i], frame, name)
    assert not controller.recoveries.any()  # sanitised at the boundary: nothing needed restoring
    if bad_steps == 1:  # one bad frame: every character walks on (0.45 m in 0.5 s at 0.6 of the walk speed)
        travelled = np.array([np.linalg.norm(a.root[:2] - b.root[:2]) for a, b in zip(got[-1], got[-16])])
        assert (travelled > 0.2).all(), travelled


def test_bad_turn_deltas_and_time_steps(bundle):
    c = Controller(bundle)
    for delta in BAD + (-1e308,):
        r = c.step(DT, Controls(move_x=0.5, turn=0.2, turn_delta=delta))[0]
        assert finite(r) and np.isfinite(c.state.pending_turn).all() and np.isfinite(c.state.heading).all()
    frame = c.frame
    for dt in (math.nan, math.inf, -math.inf, -1.0, 0.0):
        assert c.step(dt, NORMAL)[0].frame == frame  # no time passes
    assert np.isfinite(c._accumulator)
    r = c.step(1e308, NORMAL)[0]  # a stalled caller advances at most MAX_STEP_S
    assert r.frame == frame + round(MAX_STEP_S * 30) and finite(r)


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")
def test_a_poisoned_state_is_restored_and_the_motion_goes_on(bundle):
    poisoned, twin = Controller(bundle), Controller(bundle)
    for _ in range(20):
        poisoned.step(DT, NORMAL), twin.step(DT, NORMAL)
    poisoned.state.posture[0, 2, 1] = math.nan  # as if a step had left a NaN behind
    poisoned.state.traj[0, 45, 4] = math.inf
    r = poisoned.step(DT, NORMAL)[0]
    assert finite(r) and r.recoveries == 1 and poisoned.recoveries.tolist() == [1]
    # Restored to the state before that frame: from here it is the twin, one frame behind.
    for _ in range(30):
        a, b = poisoned.step(DT, NORMAL)[0], twin.step(DT, NORMAL)[0]
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.ball, b.ball)
    assert poisoned.recoveries.tolist() == [1]


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")
def test_a_network_giving_nan_holds_a_finite_pose_and_recovers(bundle):
    c = Controller(bundle, characters=2, positions=[[0, 0, 0], [0, 3, 0]])
    good = c.runtime
    for _ in range(10):
        c.step(DT, NORMAL)
    weights = dict(bundle.weights)
    weights["motion.2.bias"] = np.full_like(weights["motion.2.bias"], np.nan)
    c.runtime = Runtime(Bundle(bundle.path, weights, bundle.metadata, bundle.layout, bundle.stored_dtype))
    for _ in range(10):
        results = c.step(DT, NORMAL)
        assert all(finite(r) for r in results)
    assert c.recoveries.tolist() == [10, 10]
    start = [r.root.copy() for r in results]
    c.runtime = good  # the network is sound again: normal motion, nothing more to restore
    for _ in range(45):
        results = c.step(DT, NORMAL)
    assert all(finite(r) for r in results) and c.recoveries.tolist() == [10, 10]
    assert all(r.root[0] - s[0] > 0.3 for r, s in zip(results, start))


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")
def test_shared_ball_recovery_keeps_one_ball(bundle):
    """The characters share the ball's state, so a recovery takes all of them back one frame."""
    c = Controller(bundle, characters=2, positions=[[0, 0, 0], [1.5, 0, 0]], shared_ball=True)
    for _ in range(5):
        before = c.step(DT, [NORMAL, {}])
    c.state.posture[1, 0, 0] = math.nan
    a, b = c.step(DT, [NORMAL, {}])
    assert finite(a) and finite(b) and c.recoveries.tolist() == [0, 1]
    np.testing.assert_array_equal(a.ball, b.ball)
    np.testing.assert_array_equal(a.positions, before[0].positions)
    assert c.owner == 0


def test_start_positions_must_be_finite(bundle):
    from addon.core.errors import CourtsideError

    with pytest.raises(CourtsideError, match="finite"):
        Controller(bundle, positions=[[math.nan, 0.0, 0.0]])
    with pytest.raises(CourtsideError, match="finite"):
        Controller(bundle, yaws=[math.inf])
