"""The Control Rig: an empty whose animatable custom properties are the controller's control channels.

`courtside.add_control_rig` makes a "Control Rig" empty with one custom property per channel of
`core.control_curves.CHANNELS` (move_x ... steal, with their ranges, neutral defaults and UI data),
so an animator keys a performance in the Graph Editor. `courtside.load_control_preset` keys the rig
from a `presets/controls/*.json` file. `sample_rig(rig, frame)` reads the channels at a frame with
`fcurve.evaluate` (no depsgraph, no frame_set), which is what the live session does every tick.
"""
from __future__ import annotations

import bpy
import numpy as np

from ..core import control_curves
from ..core.control_mapping import Controls
from ..core.errors import CourtsideError
from . import anim
from .curves import clip_channels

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


def data_path(channel: str) -> str:
    return f'["{channel}"]'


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
            obj.property_overridable_library_set(data_path(name), True)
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
    for fcurve in clip_channels(action).fcurves:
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

    def controls(self, frame: float, dt: float = 1.0 / 30.0) -> Controls:
        return Controls.from_dict(self.values(frame), dt)


def sample_rig(obj, frame: float, dt: float = 1.0 / 30.0) -> Controls:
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
        container = clip_channels(action)
        for fcurve in [f for f in container.fcurves if f.data_path.startswith('["')]:
            container.fcurves.remove(fcurve)
        action.name = f"{obj.name} {curves.name}"
    for name, (times, values) in curves.channels.items():
        frames = start_frame + np.asarray(times, dtype=np.float64) * fps
        fcurve = anim.new_fcurve(container, data_path(name), 0, GROUP)
        anim.write_keys(fcurve, frames.astype(np.float32), np.asarray(values, dtype=np.float32))
        fcurve.update()
    obj["courtside_control_preset"] = curves.name
    obj.update_tag()


def scene_fps(scene) -> float:
    return scene.render.fps / scene.render.fps_base


# -- operators --------------------------------------------------------------------------------------------

_PRESET_ITEMS: list = []


def preset_items(self, context):
    global _PRESET_ITEMS
    _PRESET_ITEMS = [(name, name, str(path)) for name, path in control_curves.control_presets().items()]
    return _PRESET_ITEMS or [('NONE', "(no presets)", "")]


class COURTSIDE_OT_add_control_rig(bpy.types.Operator):
    """Add a Control Rig: an empty with animatable control channels (move, turn, dribble, shoot...) to key"""

    bl_idname = "courtside.add_control_rig"
    bl_label = "Add Control Rig"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return context.scene is not None and context.mode == 'OBJECT'

    def execute(self, context):
        obj = new_control_rig(context)
        for other in context.selected_objects:
            if other.type == 'ARMATURE' and hasattr(other, "courtside_live"):
                other.courtside_live.source = 'RIG'
                other.courtside_live.rig = obj
        self.report({'INFO'}, f"Added '{obj.name}' with {len(control_curves.CHANNELS)} control channels")
        return {'FINISHED'}


def _target_rig(context):
    obj = context.active_object
    if is_control_rig(obj):
        return obj
    live = getattr(obj, "courtside_live", None) if obj is not None else None
    if live is not None and is_control_rig(live.rig):
        return live.rig
    return None


class COURTSIDE_OT_load_control_preset(bpy.types.Operator):
    """Key the Control Rig from a control preset (presets/controls/*.json), from the scene's start frame"""

    bl_idname = "courtside.load_control_preset"
    bl_label = "Load Control Preset"
    bl_options = {'REGISTER', 'UNDO'}

    preset: bpy.props.EnumProperty(name="Preset", items=preset_items)
    filepath: bpy.props.StringProperty(name="File", subtype='FILE_PATH', options={'SKIP_SAVE'},
                                       description="A control preset file (overrides the preset name)")
    start_frame: bpy.props.IntProperty(name="Start Frame", default=-1,
                                       description="Frame of the preset's time 0 (-1: the scene's start)")

    @classmethod
    def poll(cls, context):
        if _target_rig(context) is None:
            cls.poll_message_set("Select a Control Rig (or an armature that uses one)")
            return False
        return True

    def execute(self, context):
        rig = _target_rig(context)
        try:
            curves = control_curves.load_control_preset(self.filepath or self.preset)
        except CourtsideError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        scene = context.scene
        start = scene.frame_start if self.start_frame < 0 else self.start_frame
        fps = scene_fps(scene)
        key_preset(rig, curves, start, fps)
        end = int(np.ceil(start + curves.duration * fps))
        if scene.frame_end < end:
            scene.frame_end = end
        self.report({'INFO'}, f"Keyed '{rig.name}' from '{curves.name}' ({curves.duration:g} s, "
                              f"{len(curves.channels)} channels)")
        return {'FINISHED'}


classes = (COURTSIDE_OT_add_control_rig, COURTSIDE_OT_load_control_preset)
