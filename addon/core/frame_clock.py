"""Fixed-step time keeping for the live loop: how many controller steps a timer tick owes.

Blender's window timer fires late when the viewport or the depsgraph is busy. Advancing by one
fixed 1/30 s step per tick would then play the character in slow motion (and record it so).
`FrameClock` instead accumulates the real elapsed time and pays it out in whole steps, at most
`max_steps` per tick: a short lag is caught up, a long stall (a modal dialog, a breakpoint) drops
the excess rather than running dozens of steps at once (the "spiral of death" of fixed-step loops).
"""
from __future__ import annotations

from dataclasses import dataclass, field

DEFAULT_MAX_STEPS = 4  # catch up to 4 steps (133 ms) in one tick; drop anything older


@dataclass
class FrameClock:
    step_s: float
    max_steps: int = DEFAULT_MAX_STEPS
    _last: float | None = field(default=None, init=False)
    _owed: float = field(default=0.0, init=False)
    dropped_s: float = field(default=0.0, init=False)  # real time skipped over because of stalls

    def __post_init__(self):
        if not self.step_s > 0:
            raise ValueError(f"step_s must be positive, got {self.step_s}")
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be at least 1, got {self.max_steps}")

    def start(self, now: float) -> None:
        self._last, self._owed, self.dropped_s = now, 0.0, 0.0

    def advance(self, now: float) -> int:
        """The number of steps to run for the time from the previous call to `now` (seconds, monotonic)."""
        if self._last is None:
            self.start(now)
            return 0
        elapsed = max(now - self._last, 0.0)  # a clock that went back owes nothing
        self._last = now
        self._owed += elapsed
        steps = int(self._owed / self.step_s + 1e-9)
        if steps > self.max_steps:
            self.dropped_s += (steps - self.max_steps) * self.step_s
            self._owed -= (steps - self.max_steps) * self.step_s
            steps = self.max_steps
        self._owed -= steps * self.step_s
        return steps


__all__ = ["DEFAULT_MAX_STEPS", "FrameClock"]
