"""The one encoder (core.runtime.encode): every field through a change of root frame and back,
against the rotation written out by hand; blocks and fields placed by name; the ball weight; and
the replay: fed the dataset's own outputs, the runtime rebuilds the dataset's next inputs."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from addon.core.bundle import load_bundle
from addon.core.features import (BALL_CONTROL_RADIUS, BALL_FIELDS, BALL_OUTPUT_FIELDS, CONTROL_FIELDS, OPPONENT_FIELDS,
                                 PHASE_OUTPUT_FIELDS, POSTURE_FIELDS, ROOT_FIELDS, FeatureLayout, field_slice)
from addon.core.library import load_clip
from addon.core.runtime.controller import Controller
from addon.core.runtime.encode import (BALL, KEY_SAMPLES, Columns, assemble, ball_keys, from_root, pack, to_root,
                                       unweigh)
from addon.core.runtime.settings import ControllerSettings

REPO = Path(__file__).resolve().parents[1]
DEFAULT = REPO / "presets" / "models" / "default.npz"
TABLES = {"control": CONTROL_FIELDS, "posture": POSTURE_FIELDS, "ball": BALL_FIELDS, "opponent": OPPONENT_FIELDS,
          "root": ROOT_FIELDS, "ball_output": BALL_OUTPUT_FIELDS, "phase_output": PHASE_OUTPUT_FIELDS}


@pytest.fixture(scope="module")
def default():
    if not DEFAULT.is_file():
        pytest.skip("presets/models/default.npz is not there")
    return load_bundle(DEFAULT)


def _by_hand(values, frame, yaw, origin):
    """The root-frame value of one field, written out: R(-yaw) (p - o) for points, R(-yaw) v for vectors."""
    out = np.array(values, dtype=float)
    if frame == "point":
        out = out - origin[:, None, :out.shape[-1]]
    if frame in ("point", "vector"):
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        x, y = out[..., 0].copy(), out[..., 1].copy()
        out[..., 0], out[..., 1] = c * x + s * y, -s * x + c * y
    return out


@pytest.mark.parametrize("table", sorted(TABLES))
def test_every_field_goes_to_the_root_frame_and_back(table):
    fields = TABLES[table]
    columns = Columns(fields)
    rng = np.random.default_rng(len(table))
    n, k = 4, 3
    yaw = rng.uniform(-np.pi, np.pi, n)
    facing = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    origin = rng.normal(size=(n, 3))
    rows = rng.normal(size=(n, k, columns.width))
    local = to_root(rows, columns, facing, origin)
    np.testing.assert_allclose(from_root(local, columns, facing, origin), rows, atol=1e-12)
    for f in fields:
        s = field_slice(fields, f.name)
        assert getattr(columns, f.name) == s
        np.testing.assert_allclose(local[..., s], _by_hand(rows[..., s], f.frame, yaw, origin), atol=1e-12,
                                   err_msg=f.name)


def test_pack_places_each_field_by_name_and_asks_for_all_of_them():
    columns = Columns(CONTROL_FIELDS)
    values = {f.name: np.full((2, f.size), float(i)) for i, f in enumerate(CONTROL_FIELDS)}
    rows = pack(columns, **values)
    for i, f in enumerate(CONTROL_FIELDS):
        assert (rows[:, field_slice(CONTROL_FIELDS, f.name)] == i).all()
    del values["actions"]
    with pytest.raises(KeyError):
        pack(columns, **values)


def test_assemble_places_every_block_by_name():
    layout = FeatureLayout(("a", "b", "c"))
    rows = np.random.default_rng(0).normal(size=(3, layout.output_size))
    blocks = {b.name: rows[:, b.slice] for b in layout.outputs}
    np.testing.assert_array_equal(assemble(layout.outputs, 3, **blocks), rows)
    with pytest.raises(KeyError):
        assemble(layout.outputs, 3, root=rows[:, layout.output("root")])


def test_ball_rows_weigh_by_distance_and_unweigh_back():
    facing, origin = np.array([[1.0, 0.0]]), np.zeros((1, 3))
    distances = np.array([0.0, 0.5 * BALL_CONTROL_RADIUS, BALL_CONTROL_RADIUS, 2.0])
    position = np.stack([distances, np.zeros(4), np.full(4, 0.6)], axis=-1)[None]  # (1, 4, 3)
    velocity = np.ones((1, 4, 3))
    rows = ball_keys(position, velocity, np.zeros((1, 4, 2)), facing, origin)
    np.testing.assert_allclose(rows[0, :, 0], [1.0, 0.5, 0.0, 0.0])
    known, p, v = unweigh(rows, BALL, 1e-6)
    assert known[0, :, 0].tolist() == [True, True, False, False]
    np.testing.assert_allclose(p[0, :2], position[0, :2])
    np.testing.assert_allclose(v[0, :2], velocity[0, :2])
    unknown = ball_keys(position, velocity, np.zeros((1, 4, 2)), facing, origin, known=np.zeros((1, 4)))
    assert (unknown == 0).all()


def test_mirrored_contacts_swap_left_and_right():
    assert FeatureLayout(("a",)).mirrored_contacts == [1, 0, 3, 2, 4]  # feet, hands; the ball stays


def test_state_to_rows_and_back_gives_the_state_keys(default):
    c = Controller(default, characters=2, positions=[[0.5, -1.0], [2.0, 1.0]], yaws=[0.3, -2.0])
    for _ in range(10):
        c.step(1 / 30, {"move_x": 0.7, "turn": 0.2, "dribble_y": 0.5})
    st = c.state
    x, g = c.build_inputs()
    keys = c.encoder.read_inputs(x, g, np.stack([np.cos(st.root_yaw), np.sin(st.root_yaw)], -1), st.root_pos)
    np.testing.assert_allclose(keys.control, st.traj[:, KEY_SAMPLES], atol=1e-9)
    np.testing.assert_allclose(keys.posture, st.posture, atol=1e-9)
    np.testing.assert_allclose(keys.contacts, st.contact_hist[:, KEY_SAMPLES[:7]], atol=0)


def test_replaying_dataset_outputs_rebuilds_the_dataset_inputs(default, cmu):
    """Fed the dataset's own outputs Y[t] instead of the network's, the controller's next inputs are
    the dataset's X[t + 1] and G[t + 1]: the runtime builds every column as training/dataset.py does."""
    from addon.core.analysis import analyze_clip
    from training.dataset import variant_features

    clip = load_clip(cmu / "06_02.bvh")
    X, G, Y = variant_features(analyze_clip(clip, {}), default.layout, 30.0, 0, False)
    # No posture blend, no foot locking, no root fade, no ball-floor snapping, no free-ball physics:
    # the raw outputs.
    settings = ControllerSettings(posture_blend=1.0, foot_ik=False, warmup_s=0.0, stand_fade_from=1.0,
                                  ball_contact_threshold=1e9, free_ball_physics=False, root_follow=0.0)
    controller = Controller(default, clip.skeleton, settings=settings, inputs=(X[0], G[0]), positions=[[0, 0, 0]])
    worst = {}
    for t in range(len(X) - 32):
        controller.advance(Y[t].astype(float)[None])
        if t + 1 < 30:  # the first second of history was interpolated from X[0]'s keys
            continue
        x, g = controller.build_inputs()
        for block in default.layout.inputs:
            error = np.abs(x[0, block.slice] - X[t + 1, block.slice]).max()
            worst[block.name] = max(worst.get(block.name, 0.0), error)
        worst["gating"] = max(worst.get("gating", 0.0), np.abs(g[0] - G[t + 1]).max())
    for name in ("control", "posture", "contacts", "opponent_weights", "opponent", "opponent_distances", "gating"):
        assert worst[name] < 1e-5, (name, worst[name])
    # The ball keys differ only by the capture floor's tilt (the runtime's floor is level).
    assert worst["ball"] < 0.02, worst["ball"]
