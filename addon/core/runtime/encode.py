"""The one encoder: motion in the world <-> the network's rows, through `FeatureLayout` blocks and
the field tables of `core.features` by name.

The dataset builder (`core.motion_features`, `training/dataset.py`) and the run-time controller
both go through these functions, so a training row and a run-time row are made by the same code:
- `to_root` / `from_root`: rows of a field table between the world and a root frame (x forward,
  y left, z up at the root on the floor): "point" fields are moved and turned, "vector" fields
  turned, the rest kept;
- `ball_keys`: ball positions and velocities -> weighted ball rows (w = clamp(1 - horizontal
  distance to the root / 1.25 m)), and `unweigh` back;
- `assemble`: named blocks -> one row of a layout (inputs, gating or outputs);
- `Encoder`: the controller's state -> (x, g), and the network's rows -> world values.
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from ..features import (BALL_CONTROL_RADIUS, BALL_FIELDS, BALL_KEYS, BALL_OUTPUT_FIELDS, CONTROL_FIELDS, KEY_STEP,
                        KEYS, OPPONENT_PER_KEY, OPPONENT_RADIUS, PAST_KEYS, PHASE_KEYS, PHASE_OUTPUT_FIELDS, PHASE_PER_BONE, POSTURE_FIELDS, ROOT_FIELDS,
                        FeatureLayout, field_slice, width)
from ..labels import LABELS
from .vectors import clip, length, to_local, to_world, unit, yaw_vec


class Columns:
    """A field table as column slices by name (`CONTROL.velocity`), plus the (x, y) column pairs
    a change of root frame turns and the point fields it moves."""

    def __init__(self, fields):
        self.fields = tuple(fields)
        self.width = width(fields)
        for f in fields:
            setattr(self, f.name, field_slice(fields, f.name))
        self.planar = np.array([[s.start, s.start + 1] for f in fields if f.frame in ("point", "vector")
                                for s in [field_slice(fields, f.name)]], dtype=int).reshape(-1, 2)
        self.points = tuple(field_slice(fields, f.name) for f in fields if f.frame == "point")

    def xy(self, name: str) -> slice:
        """The floor-plane part (its first two columns) of a field."""
        s = getattr(self, name)
        return slice(s.start, s.start + 2)

    def z(self, name: str) -> int:
        """The column after a field's floor-plane part (the pivot's height, ...)."""
        return getattr(self, name).start + 2


CONTROL = Columns(CONTROL_FIELDS)
POSTURE = Columns(POSTURE_FIELDS)
BALL = Columns(BALL_FIELDS)
ROOT = Columns(ROOT_FIELDS)
BALL_OUTPUT = Columns(BALL_OUTPUT_FIELDS)
PHASE_OUTPUT = Columns(PHASE_OUTPUT_FIELDS)


def _origin(origin, ndim):
    return origin.reshape((len(origin),) + (1,) * (ndim - 2) + (origin.shape[-1],))


def to_root(rows: np.ndarray, columns: Columns, facing: np.ndarray, origin: np.ndarray | None) -> np.ndarray:
    """World rows (N, ..., width) laid out as `columns` -> rows in the root frames at `origin`
    (N, 3) facing `facing` (N, 2)."""
    out = np.array(rows, dtype=float)
    for s in columns.points:
        out[..., s] -= _origin(origin, out.ndim)[..., :s.stop - s.start]
    if len(columns.planar):
        out[..., columns.planar] = to_local(facing, out[..., columns.planar])  # every 2-d vector at once
    return out


def from_root(rows: np.ndarray, columns: Columns, facing: np.ndarray, origin: np.ndarray | None) -> np.ndarray:
    """The inverse of `to_root`."""
    out = np.array(rows, dtype=float)
    if len(columns.planar):
        out[..., columns.planar] = to_world(facing, rows[..., columns.planar])
    for s in columns.points:
        out[..., s] += _origin(origin, out.ndim)[..., :s.stop - s.start]
    return out


def pack(columns: Columns, **fields) -> np.ndarray:
    """Rows (..., width) from one array (..., size) per field, every field named once."""
    if set(fields) != {f.name for f in columns.fields}:
        raise KeyError(f"fields {sorted(fields)} are not {[f.name for f in columns.fields]}")
    return np.concatenate([np.asarray(fields[f.name], dtype=float) for f in columns.fields], axis=-1)


def ball_weight(ball_xy: np.ndarray, root_xy: np.ndarray) -> np.ndarray:
    """How much the character controls the ball, 0..1: 1 at the root, 0 from 1.25 m away."""
    return clip(1.0 - length(ball_xy - root_xy) / BALL_CONTROL_RADIUS, 0.0, 1.0)


def ball_keys(position, velocity, root_xy, facing, origin, known=None) -> np.ndarray:
    """Ball rows (N, K, 7) from world positions and velocities (N, K, 3) at keys where the root is
    at `root_xy` (N, K, 2), in the root frames (facing, origin); `known` (N, K) zeroes the rest."""
    w = ball_weight(position[..., :2], root_xy)
    if known is not None:
        w = w * known
    rows = to_root(pack(BALL, weight=np.ones(position.shape[:-1] + (1,)), position=position, velocity=velocity),
                   BALL, facing, origin)
    return rows * w[..., None]


def unweigh(rows: np.ndarray, columns: Columns, threshold: float):
    """Ball rows -> (known (..., 1) where the weight is above `threshold`, position, velocity), the
    weighted fields divided by the weight where known (as they are elsewhere)."""
    w = rows[..., columns.weight]
    known = w > threshold
    safe = np.where(known, w, 1.0)
    return known, rows[..., columns.position] / safe, rows[..., columns.velocity] / safe


def opponent_free(rows: int, bones: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """No opponent: weights 0, vectors 0, per-bone distances at the 5 m clamp."""
    return np.zeros((rows, KEYS)), np.zeros((rows, KEYS * OPPONENT_PER_KEY)), np.full((rows, bones), OPPONENT_RADIUS)


def assemble(blocks, rows: int, **values) -> np.ndarray:
    """One layout row per character (rows, size) from every block by name (`layout.inputs`, ...)."""
    if set(values) != {b.name for b in blocks}:
        raise KeyError(f"blocks {sorted(values)} are not {[b.name for b in blocks]}")
    out = np.empty((rows, sum(b.size for b in blocks)))
    for b in blocks:
        out[:, b.slice] = np.asarray(values[b.name]).reshape(rows, b.size)
    return out


# -- the run-time side: the controller's state <-> rows ----------------------------------------------------

STAND, MOVE = LABELS.index("stand"), LABELS.index("move")
CONTACT_ON = 0.5  # a contact value above this is a contact
PAST = PAST_KEYS * KEY_STEP  # 30 past samples
NOW = PAST  # index of the current sample
SAMPLES = 2 * PAST + 1  # 61 trajectory samples at 30 Hz
KEY_SAMPLES = np.arange(0, SAMPLES, KEY_STEP)  # the 13 keys
BALL_SAMPLES = KEY_SAMPLES[:BALL_KEYS]  # the 7 ball / contact keys, -1 s .. now


class InputKeys(NamedTuple):
    """Network input rows read back into the world (the keys only)."""

    control: np.ndarray  # (N, KEYS, 17) control rows
    posture: np.ndarray  # (N, B, 12) posture rows, unit axes
    ball_known: np.ndarray  # (N, BALL_KEYS) the ball is under control there
    ball_position: np.ndarray  # (N, BALL_KEYS, 3)
    ball_velocity: np.ndarray  # (N, BALL_KEYS, 3)
    contacts: np.ndarray  # (N, BALL_KEYS, C)
    phases: np.ndarray  # (N, KEYS, C, 2)


class Outputs(NamedTuple):
    """One frame of network outputs, named; root-frame values except where said."""

    root: np.ndarray  # (N, 16) root rows: the step (in the old root frame), current key values
    future: np.ndarray  # (N, FUTURE_KEYS, 17) control rows
    posture: np.ndarray  # (N, B, 12)
    ball: np.ndarray  # (N, 13) ball output rows
    contacts: np.ndarray  # (N, C)
    phase_update: np.ndarray  # (N, PHASE_KEYS, C, 2)
    phase_state: np.ndarray  # (N, PHASE_KEYS, C, 2)


class Encoder:
    """The layout's rows for N characters of the controller."""

    FAR = 1.0e3  # where an unknown ball is put (its weight is 0 there)
    KNOWN_BALL = 1e-6  # an input ball weight above this is a ball under control

    def __init__(self, layout: FeatureLayout):
        self.layout = layout
        self.bones = len(layout.posture_bones)
        self.contacts = len(layout.contact_bones)

    def inputs(self, state) -> tuple[np.ndarray, np.ndarray]:
        """(x, g) raw network inputs (N, in), (N, gating) from the state, in its current root frames."""
        n, L = len(state.root_pos), self.layout
        facing, origin = yaw_vec(state.root_yaw), state.root_pos
        ball = ball_keys(state.ball_hist[:, BALL_SAMPLES], state.ball_vel_hist[:, BALL_SAMPLES],
                         state.traj[:, BALL_SAMPLES, CONTROL.position], facing, origin)
        weights, opponent, distances = opponent_free(n, self.bones)
        x = assemble(L.inputs, n, control=to_root(state.traj[:, KEY_SAMPLES], CONTROL, facing, origin),
                     posture=to_root(state.posture, POSTURE, facing, origin), ball=ball,
                     contacts=state.contact_hist[:, BALL_SAMPLES], opponent_weights=weights, opponent=opponent,
                     opponent_distances=distances)
        phases = np.concatenate([state.phase_hist[:, KEY_SAMPLES[:PAST_KEYS]], state.phase_future], axis=1)
        return x, assemble(L.gating, n, phases=phases)

    def read_inputs(self, x: np.ndarray, g: np.ndarray, facing: np.ndarray, origin: np.ndarray) -> InputKeys:
        """Raw network input rows read into the world at the roots (facing, origin)."""
        L, n = self.layout, len(x)
        control = from_root(x[:, L.input("control")].reshape(n, KEYS, CONTROL.width), CONTROL, facing, origin)
        posture = self.posture_to_world(x[:, L.input("posture")], facing, origin)
        ball = x[:, L.input("ball")].reshape(n, BALL_KEYS, BALL.width)
        known, position, velocity = unweigh(ball, BALL, self.KNOWN_BALL)
        position = to_world(facing, np.where(known, position, self.FAR)) + origin[:, None]
        velocity = to_world(facing, np.where(known, velocity, 0.0))
        return InputKeys(control, posture, known[..., 0], position, velocity,
                         x[:, L.input("contacts")].reshape(n, BALL_KEYS, self.contacts),
                         g[:, L.gate()].reshape(n, KEYS, self.contacts, PHASE_PER_BONE))

    def outputs(self, y: np.ndarray) -> Outputs:
        """The network's (de-normalised) output rows (N, out), named."""
        L, n = self.layout, len(y)
        updates = y[:, L.output("phase_updates")].reshape(n, PHASE_KEYS, self.contacts, PHASE_OUTPUT.width)
        return Outputs(y[:, L.output("root")], y[:, L.output("future_control")].reshape(n, -1, CONTROL.width),
                       y[:, L.output("posture")].reshape(n, self.bones, POSTURE.width), y[:, L.output("ball")],
                       y[:, L.output("contacts")], updates[..., PHASE_OUTPUT.update], updates[..., PHASE_OUTPUT.state])

    def neutral(self, x: np.ndarray) -> np.ndarray:
        """Input rows (N, in) made a consistent standing-still state: no root motion, facing ahead,
        standing, the contacts decided (in place; returned)."""
        L, n = self.layout, len(x)
        control = x[:, L.input("control")].reshape(n, KEYS, CONTROL.width)
        control[..., CONTROL.position] = 0.0
        control[..., CONTROL.direction] = (1.0, 0.0)
        control[..., CONTROL.velocity] = 0.0
        actions = control[..., CONTROL.actions].clip(0, 1)
        actions[..., STAND], actions[..., MOVE] = 1.0, 0.0
        control[..., CONTROL.actions] = actions
        x[:, L.input("control")] = control.reshape(n, -1)
        posture = x[:, L.input("posture")].reshape(n, self.bones, POSTURE.width)
        posture[..., POSTURE.velocity] = 0.0
        x[:, L.input("posture")] = posture.reshape(n, -1)
        x[:, L.input("contacts")] = (x[:, L.input("contacts")] > CONTACT_ON).astype(float)
        return x

    def posture_to_world(self, rows: np.ndarray, facing: np.ndarray, origin: np.ndarray) -> np.ndarray:
        """Root-frame posture rows (N, B * 12 or B, 12) -> world rows (N, B, 12) with unit axes."""
        out = from_root(rows.reshape(len(rows), self.bones, POSTURE.width), POSTURE, facing, origin)
        out[..., POSTURE.forward] = unit(out[..., POSTURE.forward])
        out[..., POSTURE.up] = unit(out[..., POSTURE.up])
        return out


@functools.lru_cache(maxsize=32)
def _key_weights(k: int, step: int, ndim: int):
    """`interpolate_keys`' sample indices and fractions (they only depend on the sizes), read-only."""
    t = np.arange((k - 1) * step + 1) / step
    lo = np.minimum(np.floor(t).astype(int), k - 2)
    frac = (t - lo).reshape((1, -1) + (1,) * (ndim - 2))
    out = (lo, lo + 1, frac)
    for a in out:
        a.flags.writeable = False
    return out


def interpolate_keys(keys: np.ndarray, step: int = KEY_STEP) -> np.ndarray:
    """(N, K, ...) values at every `step`-th sample -> (N, (K - 1) * step + 1, ...) linearly between."""
    k = keys.shape[1]
    if k == 1:
        return np.repeat(keys, 1, axis=1)  # one key: one sample
    lo, hi, frac = _key_weights(k, step, keys.ndim)
    return keys[:, lo] + (keys[:, hi] - keys[:, lo]) * frac
