"""Bake: the operators that turn motions into Actions / NLA strips on the active armature.

 - `courtside.bake_synthesis`: offline synthesis from the Control Rig's keyed channels (sampled at 30 Hz
   over its keyed range, or the seconds set) with the scene's network, in a style preset or a seed /
   amplitude (`jobs.synthesis`), baked onto the active armature;
 - `courtside.bake_recording`: the last live session's recording, per character;
 - `courtside.bake_clip`: the active library clip (with its analysis: contacts, phases, labels, ball).
All of them go through `jobs.bake.bake_take`, so every bake gets the same Action, NLA strip, ball and
signal curves. The settings (`scene.courtside_bake`) are saved with the scene; exporting the baked
takes is `export_ops`, the panel `ui.bake_panel`.
"""
from __future__ import annotations

import bpy
import numpy as np

from ...core import styles as core_styles
from ...core.errors import CourtsideError
from ..data import library, prefs, takes
from ..data.control_rig import is_control_rig, scene_fps
from ..data.network import scene_bundle
from ..jobs import bake
from ..jobs.retarget import retarget_onto
from ..jobs.synthesis import synthesize_from_rig
from . import live_ops
from .reporting import reports_errors


def settings_of(context):
    """The Bake & Export settings (`scene.courtside_bake`, ui.live_props.COURTSIDE_PG_bake_settings)."""
    return context.scene.courtside_bake


def bake_options(context, take) -> dict:
    """bake_take's keyword arguments from the scene's settings."""
    settings = settings_of(context)
    return {"frame_start": settings.frame_start if settings.use_frame_start else None,
            "reduce_error": settings.reduce_error if settings.use_reduce else None,
            "ball": settings.use_ball,
            "frame_step": scene_fps(context.scene) / take.fps if settings.real_time else 1.0}


def _fit_scene_range(scene, result) -> None:
    end = int(np.ceil(result.frame_end))
    if scene.frame_end < end:
        scene.frame_end = end


def _report_bake(operator, result, what: str) -> None:
    reduced = (f", reduced from {result.keys_before_reduction:,}" if result.keys != result.keys_before_reduction
               else "")
    verb = "Re-baked" if result.replaced else "Baked"
    operator.report({'INFO'}, f"{verb} {what} as '{result.action.name}' (frames {result.frame_start}-"
                              f"{result.frame_end:g}, {result.keys:,} keys{reduced}, {result.seconds * 1e3:.0f} ms)")


def active_armature(context):
    obj = context.active_object
    return obj if obj is not None and obj.type == 'ARMATURE' else None


# -- synthesis from a Control Rig -------------------------------------------------------------------------------

def rig_for(context, armature):
    """The Control Rig that drives `armature`: its live settings' rig, else a selected or the active rig."""
    live = getattr(armature, "courtside_live", None) if armature is not None else None
    if live is not None and is_control_rig(live.rig):
        return live.rig
    for obj in [context.active_object, *context.selected_objects]:
        if is_control_rig(obj):
            return obj
    return None


def synthesis_style(context):
    settings = settings_of(context)
    if settings.style_source == 'SEED':
        return core_styles.Style(name=f"seed {settings.seed}", seed=settings.seed, amplitude=settings.amplitude)
    if settings.style in ("", "NONE"):
        return None
    return core_styles.get_style(settings.style, prefs.user_styles_folder())


class COURTSIDE_OT_bake_synthesis(bpy.types.Operator):
    """Synthesise the Control Rig's keyed performance with the network and bake it onto the active armature"""

    bl_idname = "courtside.bake_synthesis"
    bl_label = "Bake Synthesis"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        if context.mode != 'OBJECT':
            cls.poll_message_set("Switch to Object Mode")
            return False
        armature = active_armature(context)
        if armature is None:
            cls.poll_message_set("Make the armature to bake onto the active object")
            return False
        if rig_for(context, armature) is None:
            cls.poll_message_set("Set the armature's Control Rig (Live panel) or select a Control Rig")
            return False
        return True

    @reports_errors
    def execute(self, context):
        armature = active_armature(context)
        rig = rig_for(context, armature)
        wm = context.window_manager

        def progress(done, frames):
            wm.progress_update(100.0 * done / max(frames, 1))

        settings = settings_of(context)
        wm.progress_begin(0, 100)
        try:
            take = synthesize_from_rig(context.scene, armature, rig, scene_bundle(context), synthesis_style(context),
                                       seconds=settings.seconds, name=settings.take_name.strip(), progress=progress)
            result = bake.bake_take(context.scene, armature, take, **bake_options(context, take))
        finally:
            wm.progress_end()
        _fit_scene_range(context.scene, result)
        _report_bake(self, result, f"a {take.duration:.1f} s synthesis from '{rig.name}'")
        return {'FINISHED'}


# -- the live recording -----------------------------------------------------------------------------------------

def next_live_name(armature) -> str:
    taken = {s.action.get(takes.TAKE_KEY) for s in takes.baked_strips(armature)}
    n = 1
    while f"live {n}" in taken or bpy.data.actions.get(takes.action_name(armature, f"live {n}")) is not None:
        n += 1
    return f"live {n}"


class COURTSIDE_OT_bake_recording(bpy.types.Operator):
    """Bake the last live session's recording of each character as a take (Action, NLA strip, ball)"""

    bl_idname = "courtside.bake_recording"
    bl_label = "Bake Recording"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        session = live_ops.last_session()
        if session is None or not any(len(r) for r in session.recordings):
            cls.poll_message_set("Nothing recorded yet (Record, or Shift R while live)")
            return False
        return True

    @reports_errors
    def execute(self, context):
        session = live_ops.last_session()
        if session is None:
            raise CourtsideError("no live session has run")
        if session.running:
            raise CourtsideError("Stop the live session before baking its recording")
        settings = settings_of(context)
        done = []
        for i, character in enumerate(session.characters):
            armature = character.armature
            name = settings.take_name.strip()
            if name and len(session.characters) > 1:
                name = f"{name} {armature.name}"
            take = bake.take_from_recording(session, i, name or next_live_name(armature))
            if take is None:
                continue
            options = bake_options(context, take)
            if options["frame_start"] is None and takes.courtside_track(armature) is None:
                options["frame_start"] = session.start_frame  # where it was performed
            bone_map = session.retargeted_map(i)
            if bone_map is None:
                result = bake.bake_take(context.scene, armature, take, **options)
            else:  # performed on the network's skeleton, shown through the bone map: baked the same way
                _, result = retarget_onto(context.scene, take, armature, bone_map, name=take.name, **options)
            _fit_scene_range(context.scene, result)
            done.append(result)
        if not done:
            self.report({'WARNING'}, "nothing was recorded")
            return {'CANCELLED'}
        self.report({'INFO'}, "Baked " + ", ".join(f"'{r.action.name}' ({r.keys:,} keys)" for r in done))
        return {'FINISHED'}


# -- an imported clip -------------------------------------------------------------------------------------------

class COURTSIDE_OT_bake_clip(bpy.types.Operator):
    """Bake the active library clip (with its contacts, phases, labels and ball) as a take on the active
    armature (else the clip's own), so it can be layered in the NLA and exported"""

    bl_idname = "courtside.bake_clip"
    bl_label = "Bake Clip"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        if context.mode != 'OBJECT':
            cls.poll_message_set("Switch to Object Mode")
            return False
        entry = library.active_entry(context)
        if entry is None:
            cls.poll_message_set("Import a clip first (Clip Library)")
            return False
        return True

    @reports_errors
    def execute(self, context):
        entry = library.active_entry(context)
        if entry is None:
            raise CourtsideError("no active clip in the library")
        armature = active_armature(context) or entry.armature
        settings = settings_of(context)
        take = takes.take_from_entry(context.scene, entry)
        result = bake.bake_take(context.scene, armature, take, name=settings.take_name.strip() or None,
                                **bake_options(context, take))
        _fit_scene_range(context.scene, result)
        _report_bake(self, result, f"clip '{entry.name}'")
        return {'FINISHED'}


classes = (COURTSIDE_OT_bake_synthesis, COURTSIDE_OT_bake_recording, COURTSIDE_OT_bake_clip)
