"""Keyed control performances: time -> control values, linearly interpolated (numpy only).

A control preset drives a character without a gamepad: headless synthesis (`courtside
synthesize`), tests, demos and bakes. It is a JSON file, `presets/controls/<name>.json` shipped
with Courtside or the same in a user folder:

    {"name": "crossover", "description": "...", "duration": 6.0,
     "keys": [{"time": 0.0, "move_x": 0.0},
              {"time": 1.0, "move_x": 0.6, "dribble_y": -0.8},
              {"time": 2.0, "dribble_y": 0.8}]}

Every key has a `time` in seconds (non-decreasing) and any of the channels below (the table is `core.runtime.channels.CHANNELS`). Each channel is
interpolated linearly between the keys that set it, and held before its first and after its last
key; a channel no key sets keeps its neutral value. Two keys of one channel at the same time make
a step. Values (the conventions of `core.control_mapping.Controls`):

    move_x, move_y        -1..1  left stick: travel direction and speed in the character's heading
                                 frame (x forward, y left); moving does not turn the character
    turn                  -1..1  turns the heading at turn x 2 pi rad/s (positive = left, counter-
                                 clockwise from above; 1/3 = 120 degrees per second)
    sprint                 0..1  speeds the travel up towards the sprint speed
    spin                  -1..1  a quick facing rotation, trajectory unchanged (positive = left)
    dribble_x, dribble_y  -1..1  interaction vector: where the ball is dribbled around the body
                                 (x front / behind, y left / right); 0, 0 = the network's choice
    dribble_height         0..1  0.5 = typical
    dribble_frequency      0..1  0.5 = typical
    hold, shoot, steal     0..1  buttons
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import CourtsideError
from .features import FPS
from .jsonfile import json_files, read_json
from .presets import shipped_folder
from .runtime.channels import CHANNEL_NAMES, CHANNELS, NEUTRAL

PRESETS = shipped_folder("controls")

MAX_DURATION_S = 3600.0


@dataclass(frozen=True)
class ControlCurves:
    """A keyed performance: per channel the key times and values (already validated)."""

    name: str
    duration: float
    channels: dict  # name -> (times (K,), values (K,))
    description: str = ""
    source: str = ""

    def sample(self, t: float) -> dict:
        """Every channel's value at time t (seconds) as a dict."""
        return {name: float(v) for name, v in zip(CHANNEL_NAMES, self.sample_many(np.array([t]))[0])}

    def sample_many(self, times) -> np.ndarray:
        """(T, len(CHANNEL_NAMES)) values at the given times, columns in CHANNEL_NAMES order."""
        times = np.asarray(times, dtype=float)
        out = np.empty((len(times), len(CHANNEL_NAMES)))
        for k, name in enumerate(CHANNEL_NAMES):
            if name in self.channels:
                key_times, values = self.channels[name]
                out[:, k] = np.interp(times, key_times, values)
            else:
                out[:, k] = NEUTRAL[name]
        return out

    def frames(self, fps: float = FPS, seconds: float | None = None) -> np.ndarray:
        """Values at every frame of `seconds` (default: the duration) at `fps`, (F, channels)."""
        seconds = self.duration if seconds is None else seconds
        count = max(int(round(seconds * fps)), 1)
        return self.sample_many(np.arange(count) / fps)


def curves_from_json(data, source="") -> ControlCurves:
    """Validate a preset's JSON object; every problem names the file and the key."""
    src = str(source)
    if not isinstance(data, dict):
        raise CourtsideError("a control preset must be a JSON object with 'keys'", src)
    unknown = set(data) - {"name", "description", "duration", "keys"}
    if unknown:
        raise CourtsideError(f"unknown top-level key(s): {', '.join(sorted(unknown))} "
                             "(expected name, description, duration, keys)", src)
    name = data.get("name", Path(src).stem if src else "controls")
    if not isinstance(name, str) or not name:
        raise CourtsideError("'name' must be a non-empty string", src)
    description = data.get("description", "")
    if not isinstance(description, str):
        raise CourtsideError("'description' must be a string", src)
    keys = data.get("keys")
    if not isinstance(keys, list) or not keys:
        raise CourtsideError("'keys' must be a non-empty list of {\"time\": s, channel: value, ...}", src)
    per_channel: dict = {}
    last_time = -np.inf
    for i, key in enumerate(keys):
        where = f"keys[{i}]"
        if not isinstance(key, dict):
            raise CourtsideError(f"{where} must be an object", src)
        t = key.get("time")
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not np.isfinite(t) or t < 0:
            raise CourtsideError(f"{where}.time must be a number of seconds >= 0, not {t!r}", src)
        if t < last_time:
            raise CourtsideError(f"{where}.time {t} is earlier than the key before ({last_time}); "
                                 "keys must be in time order", src)
        if t > MAX_DURATION_S:
            raise CourtsideError(f"{where}.time {t} is beyond {MAX_DURATION_S:g} s", src)
        last_time = t
        for channel, value in key.items():
            if channel == "time":
                continue
            if channel not in CHANNELS:
                raise CourtsideError(f"{where}: unknown control '{channel}' (known: {', '.join(CHANNEL_NAMES)})", src)
            low, high, _ = CHANNELS[channel]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise CourtsideError(f"{where}.{channel} must be a number, not {value!r}", src)
            if not low <= value <= high:
                raise CourtsideError(f"{where}.{channel} = {value} is outside [{low:g}, {high:g}]", src)
            per_channel.setdefault(channel, []).append((float(t), float(value)))
    if not per_channel:
        raise CourtsideError("no key sets any control value", src)
    channels = {}
    for channel, pairs in per_channel.items():
        times = np.array([p[0] for p in pairs])
        values = np.array([p[1] for p in pairs])
        # Two keys at one time make a step: the later one starts a hair after the earlier one.
        for k in range(1, len(times)):
            if times[k] <= times[k - 1]:
                times[k] = times[k - 1] + 1e-6
        channels[channel] = (times, values)
    duration = data.get("duration", max(last_time, 0.0))
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not 0 < duration <= MAX_DURATION_S:
        raise CourtsideError(f"'duration' must be a positive number of seconds, not {duration!r}", src)
    return ControlCurves(name, float(duration), channels, description, src)


def read_control_preset(path) -> ControlCurves:
    return curves_from_json(read_json(path, "control preset"), Path(path))


def control_presets(user_folder=None) -> dict[str, Path]:
    """Preset name -> file: the shipped presets, then the user's (which win on a name clash)."""
    return {path.stem: path for path in json_files(PRESETS, user_folder)}


def load_control_preset(name_or_path, user_folder=None) -> ControlCurves:
    """A preset by name (shipped or user) or by file path."""
    path = Path(name_or_path)
    if path.suffix.lower() == ".json" and path.is_file():
        return read_control_preset(path)
    presets = control_presets(user_folder)
    if str(name_or_path) not in presets:
        raise CourtsideError(f"no control preset named '{name_or_path}' "
                             f"(have: {', '.join(sorted(presets)) or 'none'})")
    return read_control_preset(presets[str(name_or_path)])


__all__ = ["ControlCurves", "CHANNELS", "CHANNEL_NAMES", "NEUTRAL", "curves_from_json", "read_control_preset",
           "control_presets", "load_control_preset", "PRESETS"]
