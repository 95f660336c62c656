"""Control Rig operators: `courtside.add_control_rig` and `courtside.load_control_preset` (data.control_rig)."""
from __future__ import annotations

import bpy
import numpy as np

from ...core import control_curves
from ..data.control_rig import is_control_rig, key_preset, new_control_rig, scene_fps
from .reporting import reports_errors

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

    @reports_errors
    def execute(self, context):
        rig = _target_rig(context)
        curves = control_curves.load_control_preset(self.filepath or self.preset)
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
