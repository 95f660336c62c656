"""Offline synthesis: a control performance (keyed control curves) run through the Controller.

`synthesize(bundle, curves, seconds, style)` steps one character at 30 Hz through
`core.runtime.controller.Controller` and returns a `Synthesis`: the motion as a `core.take.Take` (pose,
ball, predicted contacts, phases and action values) plus what the controller measured on the way
(foot ends, whether the ball was free). Deterministic for a given bundle, curves, skeleton and
style. Used by `courtside synthesize / demo / bake` and by the Blender bake operator.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import blas_threads
from .runtime.controller import Controller
from .runtime.settings import ControllerSettings
from .features import FPS
from .styles import Style
from .take import Take, TakeRecorder


@dataclass
class Synthesis:
    take: Take
    positions: np.ndarray  # (F, J, 3) world joint positions
    feet: np.ndarray  # (F, 2, 3) left and right toe tips
    ball_free: np.ndarray  # (F,) bool: the ball in flight or on the floor
    seconds_per_frame: float  # wall time of one controller step


def synthesize(bundle, curves, seconds: float, style: Style | None = None, skeleton=None,
               settings: ControllerSettings | None = None, name: str | None = None,
               progress=None) -> Synthesis:
    """Run `curves` (a `core.control_curves.ControlCurves`) for `seconds` at 30 frames a second.
    `progress(done, total)` is called every 30 frames when given."""
    with blas_threads.runtime():  # one BLAS thread: tiny products stall on a busy machine (runtime.md)
        return _synthesize(bundle, curves, seconds, style, skeleton, settings, name, progress)


def _synthesize(bundle, curves, seconds, style, skeleton, settings, name, progress) -> Synthesis:
    controller = Controller(bundle, skeleton, characters=1, style=style, settings=settings,
                            positions=[[0.0, 0.0, 0.0]])
    frames = max(int(round(seconds * FPS)), 1)
    values = curves.frames(FPS, seconds)
    skeleton = controller.skeleton
    recorder = TakeRecorder()
    positions = np.empty((frames, len(skeleton), 3))
    feet = np.empty((frames, 2, 3))
    ball_free = np.empty(frames, dtype=bool)
    started = time.perf_counter()
    for f in range(frames):
        r = controller.step(1.0 / FPS, values[f])[0]
        recorder.append(r)
        positions[f], feet[f], ball_free[f] = r.positions, r.feet, r.ball_free
        if progress is not None and (f + 1) % 30 == 0:
            progress(f + 1, frames)
    seconds_per_frame = (time.perf_counter() - started) / frames
    take = recorder.take(name or curves.name, skeleton, FPS)
    return Synthesis(take, positions, feet, ball_free, seconds_per_frame)


__all__ = ["Synthesis", "synthesize"]
