"""The control channels: the one table of their names, ranges and neutral values, and the
boundary where any controls (a dict, a `Controls`, an array) become safe (N, 12) value rows.

`core.control_curves` (keyed presets), `core.control_mapping` (gamepad / keyboard) and the
controller all read this table; columns of a value row are looked up by name (`COLUMN`).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class Channel(NamedTuple):
    low: float
    high: float
    neutral: float


CHANNELS = {
    "move_x": Channel(-1.0, 1.0, 0.0),
    "move_y": Channel(-1.0, 1.0, 0.0),
    "turn": Channel(-1.0, 1.0, 0.0),
    "sprint": Channel(0.0, 1.0, 0.0),
    "spin": Channel(-1.0, 1.0, 0.0),
    "dribble_x": Channel(-1.0, 1.0, 0.0),
    "dribble_y": Channel(-1.0, 1.0, 0.0),
    "dribble_height": Channel(0.0, 1.0, 0.5),
    "dribble_frequency": Channel(0.0, 1.0, 0.5),
    "hold": Channel(0.0, 1.0, 0.0),
    "shoot": Channel(0.0, 1.0, 0.0),
    "steal": Channel(0.0, 1.0, 0.0),
}
CHANNEL_NAMES = tuple(CHANNELS)
COLUMN = {name: k for k, name in enumerate(CHANNEL_NAMES)}  # channel -> column of a value row
NEUTRAL = {name: c.neutral for name, c in CHANNELS.items()}
NEUTRAL_VALUES = np.array([c.neutral for c in CHANNELS.values()], dtype=float)
LOW = np.array([c.low for c in CHANNELS.values()])
HIGH = np.array([c.high for c in CHANNELS.values()])
# The two-channel sticks, as columns of a value row (the pair's channels are neighbours).
MOVE = slice(COLUMN["move_x"], COLUMN["move_y"] + 1)
INTERACTION = slice(COLUMN["dribble_x"], COLUMN["dribble_y"] + 1)
assert MOVE.stop - MOVE.start == 2 and INTERACTION.stop - INTERACTION.start == 2
# Pair names a controls object may carry instead of the two channels.
_PAIRS = {"move": ("move_x", "move_y"), "interaction": ("dribble_x", "dribble_y"),
          "dribble": ("dribble_x", "dribble_y")}
MAX_TURN_DELTA = math.pi  # rad in one step (a pad's mapper gives at most 2 pi rad/s x dt)
MAX_STEP_S = 1.0  # one `step` advances at most 30 frames: a stalled caller does not spiral (nor 1e308 hang)


def turn_delta(controls):
    """The heading turn of this step in radians when the controls carry one (`Controls.turn_delta`,
    what a live pad's stick roll gives), else None (the turn rate `turn` is used)."""
    if controls is None or isinstance(controls, np.ndarray):
        return None
    value = controls.get("turn_delta") if isinstance(controls, dict) else getattr(controls, "turn_delta", None)
    return None if value is None else float(value)


def control_values(controls) -> np.ndarray:
    """(12,) values in CHANNEL_NAMES order from controls of any of these forms:

    None (neutral); a dict of channel names (as `ControlCurves.sample` gives); an object with
    those attributes, such as `core.control_mapping.Controls`; or an object with pairs `move` and
    `interaction` (or `dribble`) and the scalars. Booleans count as 0 / 1. `turn` is a fraction of
    `ControllerSettings.turn_rate` (2 pi rad/s, `control_mapping.TURN_RATE_MAX`).
    """
    out = NEUTRAL_VALUES.copy()
    if controls is None:
        return out
    if isinstance(controls, np.ndarray):
        return np.asarray(controls, dtype=float).reshape(len(CHANNEL_NAMES))
    get = controls.get if isinstance(controls, dict) else (lambda k, d=None: getattr(controls, k, d))
    for pair, (a, b) in _PAIRS.items():
        value = get(pair, None)
        if value is not None and not isinstance(value, (int, float)):
            out[COLUMN[a]], out[COLUMN[b]] = float(value[0]), float(value[1])
    for k, name in enumerate(CHANNEL_NAMES):
        value = get(name, None)
        if value is not None:
            out[k] = float(value)
    return out


def sanitise_controls(values: np.ndarray) -> np.ndarray:
    """(N, 12) control values made safe for the network: NaN is the channel's neutral value, and
    every value is clamped to its channel's range (so +-inf and 1e308 are full scale). Values that
    are in range come back unchanged, bit for bit."""
    v = np.asarray(values, dtype=float)
    return np.where(np.isnan(v), NEUTRAL_VALUES, np.clip(v, LOW, HIGH))


def safe_turn_delta(delta):
    """A per-step turn as given, clamped to a half turn; a non-finite one is ignored (None: the
    turn rate channel is used)."""
    if delta is None or not math.isfinite(delta):
        return None
    return min(max(delta, -MAX_TURN_DELTA), MAX_TURN_DELTA)


def safe_dt(dt) -> float:
    """A step's seconds: NaN, infinite or negative advance nothing, more than MAX_STEP_S that much."""
    dt = float(dt)
    return min(dt, MAX_STEP_S) if math.isfinite(dt) and dt > 0.0 else 0.0
