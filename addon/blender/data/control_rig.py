"""The Control Rig: an empty whose animatable custom properties are the controller's control channels.

`courtside.add_control_rig` (ops.rig_ops) makes a "Control Rig" empty with one custom property per channel of
`core.control_curves.CHANNELS` (move_x ... steal, with their ranges, neutral defaults and UI data),
so an animator keys a performance in the Graph Editor. `courtside.load_control_preset` keys the rig
from a `presets/controls/*.json` file. `sample_rig(rig, frame)` reads the channels at a frame with
`fcurve.evaluate` (no depsgraph, no frame_set), which is what the live session does every tick.
"""
from __future__ import annotations

import bpy
import numpy as np

from ...core import control_curves
from ...core.control_mapping import Controls
from ...core.features import FRAME_S
from . import anim

RIG_NAME = "Control Rig"
RIG_KEY = "courtside_control_rig"  # marks an object as a Control Rig
GROUP = "Controls"

DESCRIPTIONS = {
    "move_x": "Travel forward (+) / back (-) in the heading frame",
    "move_y": "Travel left (+) / right (-) in the heading frame",
    "turn": "Heading turn rate, 1 = a full turn per second (positive = left)",
    "sprint": "Speeds the travel up towards the sprint speed",
    "spin": "A quick facing rotation, trajectory unchanged (positive = left)",
    "dribble_x": "Where the ball is dribbled: in front (+) / behind (-)",
    "dribble_y": "Where the ball is dribbled: left (+) / right (-)",
    "dribble_height": "Dribble height: 0 lowest, 0.5 typical, 1 highest",
    "dribble_frequency": "Dribble frequency: 0 slowest, 0.5 typical, 1 fastest",
    "hold": "Hold / catch the ball",
    "shoot": "Shoot (held: wind-up, then release)",
    "steal": "Steal",
}


def is_control_rig(obj) -> bool:
    return obj is not None and bool(obj.get(RIG_KEY))


def ensure_channels(obj) -> None:
    """Give `obj` every channel property (neutral value, range, UI data); existing values are kept."""
    obj[RIG_KEY] = True
    for name, (low, high, neutral) in control_curves.CHANNELS.items():
        if name not in obj.keys():
            obj[name] = float(neutral)
        ui = obj.id_properties_ui(name)
        ui.update(min=low, max=high, soft_min=low, soft_max=high, default=float(neutral), step=1, precision=3,
                  description=DESCRIPTIONS.get(name, name))
        # Library overrides and the Graph Editor: animatable, overridable.
        try:
            obj.property_overridable_library_set(anim.property_path(name), True)
        except (TypeError, ValueError, AttributeError):
            pass


def new_control_rig(context, name: str = RIG_NAME):
    obj = bpy.data.objects.new(name, None)
    obj.empty_display_type = 'ARROWS'
    obj.empty_display_size = 0.5
    (context.collection or context.scene.collection).objects.link(obj)
    ensure_channels(obj)
    return obj


def _rig_fcurves(obj) -> dict:
    """channel -> F-curve of the rig's active Action (none when unanimated)."""
    anim_data = obj.animation_data
    action = anim_data.action if anim_data is not None else None
    if action is None:
        return {}
    out = {}
    for fcurve in anim.channelbag(action, create=True).fcurves:
        path = fcurve.data_path
        if path.startswith('["') and path.endswith('"]'):
            name = path[2:-2]
            if name in control_curves.CHANNELS and not fcurve.mute:
                out[name] = fcurve
    return out


class RigSampler:
    """Samples a rig's channels at frames; finds the F-curves once (the live session keeps one)."""

    def __init__(self, obj):
        self.obj = obj
        self.refresh()

    def refresh(self) -> None:
        self.fcurves = _rig_fcurves(self.obj)

    def values(self, frame: float) -> dict:
        out = {}
        for name, (low, high, neutral) in control_curves.CHANNELS.items():
            fcurve = self.fcurves.get(name)
            if fcurve is not None:
                value = fcurve.evaluate(float(frame))
            else:
                value = self.obj.get(name, neutral)
            try:
                value = float(value)
            except (TypeError, ValueError):
                value = neutral
            out[name] = min(max(value, low), high) if np.isfinite(value) else neutral
        return out

    def controls(self, frame: float, dt: float = FRAME_S) -> Controls:
        return Controls.from_dict(self.values(frame), dt)


def sample_rig(obj, frame: float, dt: float = FRAME_S) -> Controls:
    """The rig's (animated) channel values at `frame` as Controls."""
    return RigSampler(obj).controls(frame, dt)


def key_preset(obj, curves: control_curves.ControlCurves, start_frame: float, fps: float) -> None:
    """Replace the rig's channel keys with the preset's keys (time t at start_frame + t * fps)."""
    ensure_channels(obj)
    for name, (_, _, neutral) in control_curves.CHANNELS.items():
        obj[name] = float(neutral)
    anim_data = obj.animation_data
    action = anim_data.action if anim_data is not None else None
    if action is None:
        action, container = anim.new_action(f"{obj.name} {curves.name}")
        anim.assign_action(obj, action)
    else:
        container = anim.channelbag(action, create=True)
        for fcurve in [f for f in container.fcurves if f.data_path.startswith('["')]:
            container.fcurves.remove(fcurve)
        action.name = f"{obj.name} {curves.name}"
    for name, (times, values) in curves.channels.items():
        frames = start_frame + np.asarray(times, dtype=np.float64) * fps
        fcurve = anim.new_fcurve(container, anim.property_path(name), 0, GROUP)
        anim.write_keys(fcurve, frames.astype(np.float32), np.asarray(values, dtype=np.float32))
        fcurve.update()
    obj["courtside_control_preset"] = curves.name
    obj.update_tag()


def scene_fps(scene) -> float:
    return scene.render.fps / scene.render.fps_base
