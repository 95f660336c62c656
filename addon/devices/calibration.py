"""Raw pad readings to a normalised `GamepadState`: per-axis calibration and dead zones.

A parser turns report bytes into a `PadReading`: raw axis values plus, per axis, the raw values
that nominally mean -1 and +1 (for a stick) or released and fully pressed (for a trigger). Raw
values stay raw so that calibration can work on them:

- centre: learned from the idle state at connect (the median of the first readings, accepted
  only when they sit near the nominal centre, so a stick held at connect is not taken for rest);
- range: the nominal travel, widened by the extremes actually observed (a stick that reaches
  further than nominal maps its observed extreme to 1; one that falls short is helped by a
  nominal travel set inside the logical range, as for the Switch Pro Controller).

Dead zones then act on the calibrated values: radial for sticks (inner radius -> 0, outer
radius -> 1, direction kept, rescaled in between so there is no jump at the edge), axial for
triggers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..core.control_mapping import GamepadState

STICK_AXES = ("lx", "ly", "rx", "ry")
TRIGGER_AXES = ("lt", "rt")


@dataclass(frozen=True)
class PadReading:
    """One report, parsed but not calibrated.

    axes     raw values by name: lx, ly, rx, ry (sticks), lt, rt (triggers)
    ranges   per axis (raw value meaning -1, raw value meaning +1) for sticks, with +1 right / up;
             (raw released, raw fully pressed) for triggers
    buttons  names from core.control_mapping.BUTTON_NAMES that are held
    dpad     (x, y) in {-1, 0, 1}, y up
    """

    axes: dict
    ranges: dict
    buttons: frozenset = frozenset()
    dpad: tuple = (0, 0)


@dataclass(frozen=True)
class DeadZones:
    """Radial stick dead zone and axial trigger dead zone, as fractions of full travel."""

    stick_inner: float = 0.10
    stick_outer: float = 0.98
    trigger_inner: float = 0.04
    trigger_outer: float = 0.98

    def __post_init__(self):
        if not 0.0 <= self.stick_inner < self.stick_outer <= 1.0:
            raise ValueError("stick dead zone needs 0 <= inner < outer <= 1")
        if not 0.0 <= self.trigger_inner < self.trigger_outer <= 1.0:
            raise ValueError("trigger dead zone needs 0 <= inner < outer <= 1")


def radial_dead_zone(x: float, y: float, inner: float = 0.10, outer: float = 0.98) -> tuple:
    """(x, y) with magnitude m mapped to 0 below inner, 1 above outer, linear between."""
    m = math.hypot(x, y)
    if m <= inner or m == 0.0:
        return (0.0, 0.0)
    scaled = min(1.0, (m - inner) / (outer - inner))
    return (x / m * scaled, y / m * scaled)


def axial_dead_zone(v: float, inner: float = 0.04, outer: float = 0.98) -> float:
    """A 0..1 value mapped to 0 below inner, 1 above outer, linear between."""
    if v <= inner:
        return 0.0
    return min(1.0, (v - inner) / (outer - inner))


@dataclass
class AxisCalibration:
    """A stick axis: raw centre and the raw values that mean -1 and +1 (either order)."""

    center: float
    minus: float
    plus: float

    def normalize(self, raw: float) -> float:
        d = raw - self.center
        span_plus = self.plus - self.center
        span_minus = self.center - self.minus
        if span_plus == 0 or span_minus == 0:
            return 0.0
        if (d > 0) == (span_plus > 0):
            v = d / span_plus
        else:
            v = d / span_minus
        return max(-1.0, min(1.0, v))

    def observe(self, raw: float) -> None:
        """Widen the travel to an observed extreme beyond the current one."""
        if (raw - self.plus) * (self.plus - self.center) > 0:
            self.plus = raw
        elif (raw - self.minus) * (self.minus - self.center) > 0:
            self.minus = raw


@dataclass
class TriggerCalibration:
    """A trigger axis: raw value at rest and fully pressed."""

    rest: float
    full: float

    def normalize(self, raw: float) -> float:
        span = self.full - self.rest
        if span == 0:
            return 0.0
        return max(0.0, min(1.0, (raw - self.rest) / span))

    def observe(self, raw: float) -> None:
        if (raw - self.full) * (self.full - self.rest) > 0:
            self.full = raw


@dataclass
class PadCalibrator:
    """Turns PadReadings of one pad into GamepadStates, learning its calibration as it goes.

    idle_samples   readings at connect whose median becomes the rest value of each axis
    idle_tolerance how far (fraction of the half travel) an idle reading may sit from the
                   nominal centre and still be taken as rest
    learn_extremes widen each axis' travel to the extremes observed
    """

    dead_zones: DeadZones = field(default_factory=DeadZones)
    idle_samples: int = 8
    idle_tolerance: float = 0.25
    learn_extremes: bool = True
    axes: dict = field(default_factory=dict)       # name -> AxisCalibration | TriggerCalibration
    _idle: dict = field(default_factory=dict)      # name -> raw values seen at connect
    _learned: set = field(default_factory=set)

    def reset(self) -> None:
        self.axes.clear()
        self._idle.clear()
        self._learned.clear()

    def _calibration(self, name: str, lo: float, hi: float):
        cal = self.axes.get(name)
        if cal is None:
            if name in TRIGGER_AXES:
                cal = TriggerCalibration(rest=lo, full=hi)
            else:
                cal = AxisCalibration(center=(lo + hi) / 2.0, minus=lo, plus=hi)
            self.axes[name] = cal
        return cal

    def _learn_idle(self, name: str, raw: float, lo: float, hi: float, cal) -> None:
        if name in self._learned:
            return
        nominal = lo if name in TRIGGER_AXES else (lo + hi) / 2.0
        half = abs(hi - lo) if name in TRIGGER_AXES else abs(hi - lo) / 2.0
        seen = self._idle.setdefault(name, [])
        if half > 0 and abs(raw - nominal) <= self.idle_tolerance * half:
            seen.append(raw)
        if len(seen) >= self.idle_samples:
            rest = sorted(seen)[len(seen) // 2]
            if isinstance(cal, TriggerCalibration):
                cal.rest = rest
            else:
                cal.center = rest
            self._learned.add(name)

    @property
    def idle_learned(self) -> bool:
        return bool(self.axes) and all(name in self._learned for name in self.axes)

    def process(self, reading: PadReading) -> GamepadState:
        values = {}
        for name, raw in reading.axes.items():
            lo, hi = reading.ranges[name]
            cal = self._calibration(name, lo, hi)
            self._learn_idle(name, raw, lo, hi, cal)
            if self.learn_extremes:
                cal.observe(raw)
            values[name] = cal.normalize(raw)
        dz = self.dead_zones
        left = radial_dead_zone(values.get("lx", 0.0), values.get("ly", 0.0), dz.stick_inner, dz.stick_outer)
        right = radial_dead_zone(values.get("rx", 0.0), values.get("ry", 0.0), dz.stick_inner, dz.stick_outer)
        lt = axial_dead_zone(values.get("lt", 0.0), dz.trigger_inner, dz.trigger_outer)
        rt = axial_dead_zone(values.get("rt", 0.0), dz.trigger_inner, dz.trigger_outer)
        buttons = frozenset(reading.buttons)
        return GamepadState(
            left_stick=left, right_stick=right, left_trigger=lt, right_trigger=rt,
            left_stick_pressed="left_stick" in buttons, right_stick_pressed="right_stick" in buttons,
            buttons=buttons, dpad=tuple(reading.dpad), connected=True)


def dpad_buttons(dx: int, dy: int) -> set:
    out = set()
    if dy > 0:
        out.add("dpad_up")
    if dy < 0:
        out.add("dpad_down")
    if dx > 0:
        out.add("dpad_right")
    if dx < 0:
        out.add("dpad_left")
    return out


def dpad_from_buttons(buttons) -> tuple:
    return (int("dpad_right" in buttons) - int("dpad_left" in buttons),
            int("dpad_up" in buttons) - int("dpad_down" in buttons))


__all__ = ["PadReading", "DeadZones", "radial_dead_zone", "axial_dead_zone", "AxisCalibration",
           "TriggerCalibration", "PadCalibrator", "dpad_buttons", "dpad_from_buttons", "STICK_AXES",
           "TRIGGER_AXES"]
