"""Measurements of the controller's motion: foot skating and step responses (lmp.md section 11)."""
from __future__ import annotations

import math

import numpy as np

from ..features import FPS, FRAME_S
from .controller import Controller
from .rig import skeleton_for_bundle
from .settings import ControllerSettings

SKATING_HEIGHT_M = 0.025  # H: a foot end this high above the floor counts half
REACHED = 0.9  # t90: the share of a target that counts as reached
STOPPED = 0.1  # a stop: the share of the speed before it that counts as stopped
SMOOTH_FRAMES = 6  # the velocity's moving average (0.2 s)


def foot_skating(toes: np.ndarray, fps: float = FPS, floor: float = 0.0, height: float = SKATING_HEIGHT_M) -> float:
    """Foot skating (lmp.md section 11) of foot-end tracks (F, feet, 3): the mean over frames of the
    summed horizontal foot speed x clamp(2 - 2^(h / H), 0, 1), H = 2.5 cm; in m/s."""
    h = toes[..., 2] - floor
    speed = np.linalg.norm(np.diff(toes[..., :2], axis=0), axis=-1) * fps
    weight = np.clip(2.0 - 2.0 ** (h[1:] / height), 0.0, 1.0)
    return float((speed * weight).sum(axis=1).mean()) if len(speed) else 0.0


# The movements of `responsiveness`: (controls before, controls after the change at 2 s, kind).
RESPONSE_MOVES = {
    "forward": ({}, {"move_x": 1.0}, "velocity"),
    "backward": ({}, {"move_x": -1.0}, "velocity"),
    "sidestep": ({}, {"move_y": 1.0}, "velocity"),
    "turn": ({"move_x": 0.5}, {"move_x": 0.5, "turn": 1.0 / 3.0}, "facing"),
    "stop": ({"move_x": 1.0}, {}, "stop"),
}


def responsiveness(bundle, skeleton=None, settings: ControllerSettings | None = None, moves=None,
                   before_s: float = 2.0, after_s: float = 3.0, turn_deg: float = 90.0) -> dict:
    """Step responses per movement (lmp.md section 11: time to reach the target speed / facing).

    Each movement runs `before_s` with its first controls, then switches. Velocity moves: the
    target is the stick's velocity in the heading frame; `t90_target` is the time until the root's
    velocity along the target direction (0.2 s average) reaches 90 % of the target speed, `t90` the
    time to 90 % of its own final value (the mean over the last second), `final` that value and
    `drift_deg` how far the facing wandered. Turn: turn = 1/3 (120 degrees per second) for
    `turn_deg` of heading; `t90` is the time until the facing has turned 90 % of it, `lag` what
    that is after the heading got there. Stop: `t90` is the time until the speed is below 10 % of
    the speed before the stop.
    """
    settings = settings or ControllerSettings()
    skeleton = skeleton if skeleton is not None else skeleton_for_bundle(bundle)
    out = {}
    for name in moves or RESPONSE_MOVES:
        before, after, kind = RESPONSE_MOVES[name]
        controller = Controller(bundle, skeleton, settings=settings, positions=[[0.0, 0.0, 0.0]])
        turn_s = math.radians(turn_deg) / (settings.turn_rate * abs(after.get("turn", 1.0) or 1.0))
        frames_before, frames = int(before_s * FPS), int((before_s + after_s) * FPS)
        roots, yaws = [], []
        for f in range(frames):
            t = f / FPS - before_s
            controls = dict(before if t < 0 else after)
            if kind == "facing" and t >= turn_s:
                controls["turn"] = 0.0
            result = controller.step(FRAME_S, controls)[0]
            roots.append(result.root[:2])
            yaws.append(math.atan2(result.facing[1], result.facing[0]))
        roots, yaws = np.array(roots), np.unwrap(np.array(yaws))
        velocity = np.gradient(roots, axis=0) * FPS
        kernel = np.ones(SMOOTH_FRAMES) / SMOOTH_FRAMES
        smooth = np.stack([np.convolve(velocity[:, k], kernel, mode="same") for k in range(2)], axis=-1)
        after_part = slice(frames_before, frames)
        times = np.arange(frames - frames_before) / FPS
        if kind == "velocity":
            stick = np.array([after.get("move_x", 0.0), after.get("move_y", 0.0)])
            speed = float(np.linalg.norm(stick)) * settings.walk_speed
            heading = yaws[frames_before]
            direction = np.array([math.cos(heading), math.sin(heading)])
            direction = np.array([direction[0] * stick[0] - direction[1] * stick[1],
                                  direction[1] * stick[0] + direction[0] * stick[1]]) / max(np.linalg.norm(stick), 1e-9)
            along = smooth[after_part] @ direction
            final = float(along[-int(FPS):].mean())
            out[name] = {"target": speed, "final": final,
                         "t90_target": _first_time(times, along >= REACHED * speed),
                         "t90": _first_time(times, along >= REACHED * final) if final > 0 else None,
                         "drift_deg": float(np.degrees(np.abs(yaws[after_part] - yaws[frames_before]).max()))}
        elif kind == "facing":
            turned = np.degrees(yaws[after_part] - yaws[frames_before])
            t90 = _first_time(times, turned >= REACHED * turn_deg)
            out[name] = {"target": turn_deg, "final": float(turned[-1]), "t90": t90,
                         "lag": None if t90 is None else max(t90 - REACHED * turn_s, 0.0)}
        else:
            speed = np.linalg.norm(smooth, axis=-1)
            start = float(speed[frames_before - int(FPS / 2):frames_before].mean())
            out[name] = {"target": 0.0, "start": start, "final": float(speed[-int(FPS):].mean()),
                         "t90": _first_time(times, speed[after_part] <= STOPPED * start)}
    return out


def _first_time(times, mask):
    hits = np.flatnonzero(mask)
    return None if len(hits) == 0 else float(times[hits[0]])
