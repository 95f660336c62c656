"""Bake & Export: the operators and the sidebar panel that turn motions into Actions / NLA strips and files.

 - `courtside.bake_synthesis`: offline synthesis from the Control Rig's keyed channels (sampled at 30 Hz
   over its keyed range, or the seconds set) with the scene's network, in a style preset or a seed /
   amplitude, baked onto the active armature;
 - `courtside.bake_recording`: the last live session's recording, per character;
 - `courtside.bake_clip`: the active library clip (with its analysis: contacts, phases, labels, ball);
 - `courtside.export_usd` / `courtside.export_exr`: the baked takes of the active armature to UsdSkel
   (`addon.exporters.usd_skel.write_usd`) or an EXR bone texture (`exr_texture.write_bone_texture`);
   `export_usd` can instead run Blender's own USD exporter for the whole scene.
All of them go through `bake.bake_take` / `bake.baked_takes`, so every bake gets the same Action, NLA
strip, ball and signal curves. The settings (`scene.courtside_bake`) are saved with the scene.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import bpy
import numpy as np
from bpy_extras.io_utils import ExportHelper

from ..core import control_curves
from ..core import styles as core_styles
from ..core.clip import snap_fps
from ..core.atomic import write_atomic_path
from ..core.errors import CourtsideError
from ..core.labels import values_from_segments
from ..core.retime import common_rate
from . import bake, clip_store, control_rig, live_ops, live_session, live_ui
from .curves import clip_channels
from .panels import SidebarPanel

SYNTHESIS_FPS = 30.0  # the controller's rate (core.features.FPS)


def _style_items(self, context):
    return live_ui.style_items(self, context)


class COURTSIDE_PG_bake_settings(bpy.types.PropertyGroup):
    """What the Bake & Export panel's buttons use (scene.courtside_bake)."""

    take_name: bpy.props.StringProperty(
        name="Take Name", description="Name of the baked take (empty: the preset's, the clip's or 'live <n>'); "
                                      "baking a name again replaces that take")
    use_frame_start: bpy.props.BoolProperty(
        name="Set Start Frame", description="Bake at this start frame (off: a re-baked take stays where it is, a "
                                            "new one goes after the last strip of the Courtside track)")
    frame_start: bpy.props.IntProperty(name="Start Frame", default=1)
    real_time: bpy.props.BoolProperty(
        name="Real Time", default=True,
        description="Key the take at the scene's frame rate so it plays in real time (off: one take frame per "
                    "scene frame)")
    use_reduce: bpy.props.BoolProperty(
        name="Reduce Keys", description="Drop the keys linear interpolation can do without, within the error")
    reduce_error: bpy.props.FloatProperty(
        name="Max Error", default=1e-3, min=0.0, soft_max=0.05, precision=5, step=0.01,
        description="Largest change a reduction may make to any channel (quaternion components, metres, signals)")
    use_ball: bpy.props.BoolProperty(name="Bake Ball", default=True,
                                     description="Key the take's ball on the armature's ball sphere")
    seconds: bpy.props.FloatProperty(
        name="Seconds", default=0.0, min=0.0, soft_max=120.0, unit='TIME_ABSOLUTE',
        description="Length of the synthesis (0: the Control Rig's keyed range)")
    style_source: bpy.props.EnumProperty(name="Style", default='PRESET', items=[
        ('PRESET', "Preset", "A style preset (shipped or user)"),
        ('SEED', "Seed", "A noise seed and amplitude")])
    style: bpy.props.EnumProperty(name="Style Preset", items=_style_items,
                                  description="Noise-seed style preset of the synthesis")
    seed: bpy.props.IntProperty(name="Seed", default=1, min=0)
    amplitude: bpy.props.FloatProperty(name="Amplitude", default=0.5, min=0.0, max=core_styles.MAX_AMPLITUDE)

    @classmethod
    def register(cls):
        bpy.types.Scene.courtside_bake = bpy.props.PointerProperty(type=cls)

    @classmethod
    def unregister(cls):
        del bpy.types.Scene.courtside_bake


# -- helpers ------------------------------------------------------------------------------------------------

def settings_of(context) -> COURTSIDE_PG_bake_settings:
    return context.scene.courtside_bake


def _scene_fps(scene) -> float:
    return scene.render.fps / scene.render.fps_base


def bake_options(context, take) -> dict:
    """bake_take's keyword arguments from the scene's settings."""
    settings = settings_of(context)
    return {"frame_start": settings.frame_start if settings.use_frame_start else None,
            "reduce_error": settings.reduce_error if settings.use_reduce else None,
            "ball": settings.use_ball,
            "frame_step": _scene_fps(context.scene) / take.fps if settings.real_time else 1.0}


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


def _active_armature(context):
    obj = context.active_object
    return obj if obj is not None and obj.type == 'ARMATURE' else None


# The exporters are also a Python API (keyword `overwrite=True`); in the UI the same choice is a checkbox.
OVERWRITE_HINT = "tick Overwrite in the export options (file browser side panel) to replace it"


def _for_the_ui(error: CourtsideError) -> str:
    return str(error).replace("pass overwrite=True to replace it", OVERWRITE_HINT)


def _unexpected(operator, error: Exception) -> set:
    import traceback  # noqa: PLC0415

    traceback.print_exc()
    operator.report({'ERROR'}, f"unexpected error ({type(error).__name__}: {error})")
    return {'CANCELLED'}


# -- synthesis from a Control Rig -------------------------------------------------------------------------------

def rig_for(context, armature):
    """The Control Rig that drives `armature`: its live settings' rig, else a selected or the active rig."""
    live = getattr(armature, "courtside_live", None) if armature is not None else None
    if live is not None and control_rig.is_control_rig(live.rig):
        return live.rig
    for obj in [context.active_object, *context.selected_objects]:
        if control_rig.is_control_rig(obj):
            return obj
    return None


def rig_keyed_range(rig) -> tuple[float, float] | None:
    anim_data = rig.animation_data
    action = anim_data.action if anim_data is not None else None
    if action is None:
        return None
    ranges = [tuple(f.range()) for f in clip_channels(action).fcurves if len(f.keyframe_points)]
    if not ranges:
        return None
    return min(r[0] for r in ranges), max(r[1] for r in ranges)


def rig_control_curves(rig, scene, start_frame: float, seconds: float, name: str) -> control_curves.ControlCurves:
    """The rig's channels sampled every 1/30 s from `start_frame` (scene frames) as core ControlCurves."""
    fps = _scene_fps(scene)
    count = max(int(round(seconds * SYNTHESIS_FPS)), 1)
    times = np.arange(count) / SYNTHESIS_FPS
    sampler = control_rig.RigSampler(rig)
    rows = [sampler.values(start_frame + t * fps) for t in times]
    channels = {c: (times.copy(), np.array([r[c] for r in rows], dtype=np.float64))
                for c in control_curves.CHANNEL_NAMES}
    return control_curves.ControlCurves(name=name, duration=float(seconds), channels=channels,
                                        source=f"Control Rig '{rig.name}'")


def synthesis_style(context):
    settings = settings_of(context)
    if settings.style_source == 'SEED':
        return core_styles.Style(name=f"seed {settings.seed}", seed=settings.seed, amplitude=settings.amplitude)
    if settings.style in ("", "NONE"):
        return None
    return core_styles.get_style(settings.style, live_ui.user_styles_folder())


def synthesize_from_rig(context, armature, rig, progress=None):
    """The synthesis of the rig's performance for `armature` (its skeleton, starting under its origin)."""
    from ..core.synthesis import synthesize  # noqa: PLC0415

    scene = context.scene
    settings = settings_of(context)
    keyed = rig_keyed_range(rig)
    if keyed is None:
        raise CourtsideError(f"Control Rig '{rig.name}' has no keys; key its channels or load a control preset")
    seconds = settings.seconds or (keyed[1] - keyed[0]) / _scene_fps(scene)
    if seconds <= 0:
        raise CourtsideError(f"Control Rig '{rig.name}' is keyed on one frame only; set the Seconds to synthesise")
    bundle = live_ops.scene_bundle(context)
    skeleton = live_session.skeleton_from_armature(armature, bundle.skeleton_names)
    name = settings.take_name.strip() or str(rig.get("courtside_control_preset") or rig.name)
    curves = rig_control_curves(rig, scene, keyed[0], seconds, name)
    take = synthesize(bundle, curves, seconds, synthesis_style(context), skeleton=skeleton, name=name,
                      progress=progress).take
    return shifted_to(take, armature)


def shifted_to(take, armature):
    """The take moved on the floor to start under the armature's origin (as the live session places it)."""
    offset = np.array(armature.matrix_world.translation, dtype=np.float64)
    offset[2] = 0.0
    if not offset.any():
        return take
    roots = take.skeleton.parents < 0
    translations = take.translations.copy()
    translations[:, roots] += offset
    ball = take.ball + offset if take.ball is not None else None
    return replace(take, translations=translations, ball=ball)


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
        armature = _active_armature(context)
        if armature is None:
            cls.poll_message_set("Make the armature to bake onto the active object")
            return False
        if rig_for(context, armature) is None:
            cls.poll_message_set("Set the armature's Control Rig (Live panel) or select a Control Rig")
            return False
        return True

    def execute(self, context):
        armature = _active_armature(context)
        rig = rig_for(context, armature)
        wm = context.window_manager

        def progress(done, frames):
            wm.progress_update(100.0 * done / max(frames, 1))

        wm.progress_begin(0, 100)
        try:
            take = synthesize_from_rig(context, armature, rig, progress)
            result = bake.bake_take(context.scene, armature, take, **bake_options(context, take))
        except CourtsideError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        except Exception as error:  # noqa: BLE001 - a report, never a traceback in the UI
            return _unexpected(self, error)
        finally:
            wm.progress_end()
        _fit_scene_range(context.scene, result)
        _report_bake(self, result, f"a {take.duration:.1f} s synthesis from '{rig.name}'")
        return {'FINISHED'}


# -- the live recording -----------------------------------------------------------------------------------------

def next_live_name(armature) -> str:
    taken = {s.action.get(bake.TAKE_KEY) for s in bake.baked_strips(armature)}
    n = 1
    while f"live {n}" in taken or bpy.data.actions.get(bake.action_name(armature, f"live {n}")) is not None:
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

    def execute(self, context):
        session = live_ops.last_session()
        if session is None:
            self.report({'ERROR'}, "no live session has run")
            return {'CANCELLED'}
        if session.running:
            self.report({'ERROR'}, "Stop the live session before baking its recording")
            return {'CANCELLED'}
        settings = settings_of(context)
        done = []
        try:
            for i, character in enumerate(session.characters):
                armature = character.armature
                name = settings.take_name.strip()
                if name and len(session.characters) > 1:
                    name = f"{name} {armature.name}"
                take = bake.take_from_recording(session, i, name or next_live_name(armature))
                if take is None:
                    continue
                options = bake_options(context, take)
                if options["frame_start"] is None and bake.courtside_track(armature) is None:
                    options["frame_start"] = session.start_frame  # where it was performed
                result = bake.bake_take(context.scene, armature, take, **options)
                _fit_scene_range(context.scene, result)
                done.append(result)
        except CourtsideError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        except Exception as error:  # noqa: BLE001
            return _unexpected(self, error)
        if not done:
            self.report({'WARNING'}, "nothing was recorded")
            return {'CANCELLED'}
        self.report({'INFO'}, "Baked " + ", ".join(f"'{r.action.name}' ({r.keys:,} keys)" for r in done))
        return {'FINISHED'}


# -- an imported clip -------------------------------------------------------------------------------------------

def take_from_entry(context, entry):
    """The library entry's clip as a Take: its Action's pose and analysis curves, its label segments
    (when it has any) and its ball object's track."""
    if entry.armature is None or entry.action is None:
        raise CourtsideError(f"clip '{entry.name}' has lost its armature or Action; re-import it", entry.filepath)
    ball_action = None
    ball = entry.ball_object
    if ball is not None and ball.animation_data is not None:
        ball_action = ball.animation_data.action
    take = bake.take_from_armature(context.scene, entry.armature, entry.action, ball_action=ball_action)
    changes = {"name": entry.name}
    if entry.fps > 0:
        changes["fps"] = snap_fps(entry.fps)
    if len(entry.segments):
        changes["labels"] = values_from_segments(clip_store.segments_of(entry), take.frames).astype(np.float32)
    return replace(take, **changes).validate()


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
        entry = clip_store.active_entry(context)
        if entry is None:
            cls.poll_message_set("Import a clip first (Clip Library)")
            return False
        return True

    def execute(self, context):
        entry = clip_store.active_entry(context)
        if entry is None:
            self.report({'ERROR'}, "no active clip in the library")
            return {'CANCELLED'}
        armature = _active_armature(context) or entry.armature
        settings = settings_of(context)
        try:
            take = take_from_entry(context, entry)
            result = bake.bake_take(context.scene, armature, take, name=settings.take_name.strip() or None,
                                    **bake_options(context, take))
        except CourtsideError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        except Exception as error:  # noqa: BLE001
            return _unexpected(self, error)
        _fit_scene_range(context.scene, result)
        _report_bake(self, result, f"clip '{entry.name}'")
        return {'FINISHED'}


# -- export -------------------------------------------------------------------------------------------------------

ALL_TAKES = "__ALL__"
_TAKE_ITEMS: list = []


def _take_items(self, context, with_all: bool):
    global _TAKE_ITEMS
    armature = _active_armature(context) if context is not None else None
    items = [(ALL_TAKES, "All Baked Takes", "Every strip of the Courtside track, one USD variant each")] \
        if with_all else []
    if armature is not None:
        for strip in bake.baked_strips(armature):
            name = str(strip.action.get(bake.TAKE_KEY) or strip.action.name)
            items.append((name, name, f"Strip '{strip.name}', Action '{strip.action.name}'"))
        if not bake.baked_strips(armature) and armature.animation_data and armature.animation_data.action:
            action = armature.animation_data.action
            items.append((action.name, action.name, "The armature's active Action"))
    _TAKE_ITEMS = items or [('NONE', "(nothing baked)", "")]
    return _TAKE_ITEMS


def _usd_take_items(self, context):
    return _take_items(self, context, True)


def _exr_take_items(self, context):
    return _take_items(self, context, False)


def takes_to_export(context, armature, which: str) -> list:
    """The armature's baked takes (or its active Action), all or the one named `which`."""
    takes = bake.baked_takes(context.scene, armature)
    if not takes:
        raise CourtsideError(f"armature '{armature.name}' has nothing to export: bake a take or give it an Action")
    if which in (ALL_TAKES, "", "NONE"):
        return takes
    chosen = [t for t in takes if t.name == which]
    if not chosen:
        chosen = [t for t in takes if which in (t.name, bake.action_name(armature, t.name))]
    if not chosen:
        raise CourtsideError(f"armature '{armature.name}' has no baked take '{which}' "
                             f"(have: {', '.join(t.name for t in takes)})")
    return chosen


def _export_poll(cls, context) -> bool:
    if _active_armature(context) is None:
        cls.poll_message_set("Make the armature whose takes to export the active object")
        return False
    return True


def blender_usd_export(path: Path, overwrite: bool) -> None:
    """Blender's own USD exporter for the whole scene (meshes included), written to a temporary name in the
    same folder and renamed, so a failed export leaves no half-written file."""
    if path.suffix.lower() not in (".usd", ".usda", ".usdc"):
        raise CourtsideError(f"a USD file must end in .usd, .usda or .usdc, not '{path.suffix}'", path)
    if path.exists() and not overwrite:
        raise CourtsideError(f"the file exists; {OVERWRITE_HINT}", path)
    if not path.parent.is_dir():
        raise CourtsideError("no such folder", path.parent)
    def export(temporary: Path) -> None:
        try:
            status = bpy.ops.wm.usd_export(filepath=str(temporary), export_animation=True,
                                           selected_objects_only=False, check_existing=False)
        except RuntimeError as error:
            raise CourtsideError(f"Blender's USD exporter failed: {str(error).strip().splitlines()[-1]}",
                                 path) from None
        if 'FINISHED' not in status:
            raise CourtsideError("Blender's USD exporter wrote nothing", path)

    write_atomic_path(path, export)


class COURTSIDE_OT_export_usd(bpy.types.Operator, ExportHelper):
    """Export the active armature's baked takes to USD (UsdSkel: one skeleton, a variant per take, the ball
    and the signals), or the whole scene with Blender's USD exporter"""

    bl_idname = "courtside.export_usd"
    bl_label = "Export USD"
    bl_options = {'REGISTER', 'UNDO'}

    filename_ext = ".usda"
    check_extension = None  # .usd, .usda and .usdc are all fine: leave what the user typed
    filter_glob: bpy.props.StringProperty(default="*.usd;*.usda;*.usdc", options={'HIDDEN'})
    take: bpy.props.EnumProperty(name="Takes", items=_usd_take_items,
                                 description="Which baked take(s) to export")
    up_axis: bpy.props.EnumProperty(name="Up Axis", default='Z', items=[
        ('Z', "Z Up", "Blender's axes"), ('Y', "Y Up", "Game engines' axes (-90 degrees about X)")])
    overwrite: bpy.props.BoolProperty(name="Overwrite", description="Replace the file when it exists")
    # One USD stage has one time-code rate: a baked CMU clip (120 fps) beside live and synthesis takes
    # (30 fps) is resampled here instead of refused.
    rate: bpy.props.EnumProperty(
        name="Frame Rate", default='SCENE',
        description="When the takes have different frame rates, resample them to one (rotations slerp, "
                    "translations and ball linear, contacts and labels nearest frame)",
        items=[('SCENE', "Scene Rate", "The scene's frame rate (Output Properties)"),
               ('LOWEST', "Lowest Take Rate", "The slowest take's rate: faster takes are downsampled"),
               ('HIGHEST', "Highest Take Rate", "The fastest take's rate: slower takes get in-between frames")])
    use_blender_exporter: bpy.props.BoolProperty(
        name="Blender's USD Exporter",
        description="Export the whole scene (meshes, materials, armatures) with Blender's own USD exporter instead "
                    "of Courtside's UsdSkel takes")

    @classmethod
    def poll(cls, context):
        return _export_poll(cls, context)

    def execute(self, context):
        path = Path(bpy.path.abspath(self.filepath))
        if path.name and not path.suffix:
            path = path.with_suffix(self.filename_ext)
        try:
            if self.use_blender_exporter:
                blender_usd_export(path, self.overwrite)
                self.report({'INFO'}, f"Exported the scene with Blender's USD exporter to {path}")
                return {'FINISHED'}
            from ..exporters.usd_skel import write_usd  # noqa: PLC0415 - loads pxr only when exporting
            takes = takes_to_export(context, _active_armature(context), self.take)
            takes, resampled = common_rate(takes, _scene_fps(context.scene), mode=self.rate.lower())
            write_usd(path, takes, up_axis=self.up_axis, overwrite=self.overwrite)
        except CourtsideError as error:
            self.report({'ERROR'}, _for_the_ui(error))
            return {'CANCELLED'}
        except Exception as error:  # noqa: BLE001
            return _unexpected(self, error)
        done = "; ".join(resampled)
        self.report({'INFO'}, f"Exported {len(takes)} take(s) ({', '.join(t.name for t in takes)}) at "
                              f"{takes[0].fps:g} fps to {path}" + (f" ({done})" if done else ""))
        return {'FINISHED'}


class COURTSIDE_OT_export_exr(bpy.types.Operator, ExportHelper):
    """Export one baked take of the active armature as an EXR bone texture (a row per frame, a column per bone)"""

    bl_idname = "courtside.export_exr"
    bl_label = "Export EXR Bone Texture"
    bl_options = {'REGISTER', 'UNDO'}

    filename_ext = ".exr"
    filter_glob: bpy.props.StringProperty(default="*.exr", options={'HIDDEN'})
    take: bpy.props.EnumProperty(name="Take", items=_exr_take_items, description="Which baked take to export")
    space: bpy.props.EnumProperty(name="Space", default='world', items=[
        ('world', "World", "World positions and rotations"), ('local', "Local", "Local translations and rotations")])
    overwrite: bpy.props.BoolProperty(name="Overwrite", description="Replace the file when it exists")

    @classmethod
    def poll(cls, context):
        return _export_poll(cls, context)

    def execute(self, context):
        path = Path(bpy.path.abspath(self.filepath))
        try:
            from ..exporters.exr_texture import write_bone_texture  # noqa: PLC0415
            takes = takes_to_export(context, _active_armature(context), self.take)
            take = takes[0]
            write_bone_texture(path, take, overwrite=self.overwrite, space=self.space)
        except CourtsideError as error:
            self.report({'ERROR'}, _for_the_ui(error))
            return {'CANCELLED'}
        except Exception as error:  # noqa: BLE001
            return _unexpected(self, error)
        self.report({'INFO'}, f"Exported '{take.name}' ({take.frames} frames, {len(take.skeleton)} bones) to {path}")
        return {'FINISHED'}


# -- the panel -------------------------------------------------------------------------------------------------------

class COURTSIDE_PT_bake(SidebarPanel, bpy.types.Panel):
    bl_idname = "COURTSIDE_PT_bake"
    bl_label = "Bake & Export"

    @classmethod
    def poll(cls, context):
        return super().poll(context) and getattr(context.scene, "courtside_bake", None) is not None

    def draw(self, context):
        layout = self.layout
        settings = settings_of(context)
        armature = _active_armature(context)
        layout.label(text=f"Onto: {armature.name}" if armature else "Make an armature active", icon='ARMATURE_DATA')
        col = layout.column(align=True)
        col.use_property_split = True
        col.use_property_decorate = False
        col.prop(settings, "take_name", text="Take")
        row = col.row(align=True, heading="Start Frame")
        row.prop(settings, "use_frame_start", text="")
        sub = row.row(align=True)
        sub.active = settings.use_frame_start
        sub.prop(settings, "frame_start", text="")
        col.prop(settings, "real_time")
        col.prop(settings, "use_ball")
        row = col.row(align=True, heading="Reduce Keys")
        row.prop(settings, "use_reduce", text="")
        sub = row.row(align=True)
        sub.active = settings.use_reduce
        sub.prop(settings, "reduce_error", text="")

        box = layout.box()
        box.label(text="Synthesis", icon='ARMATURE_DATA')
        col = box.column(align=True)
        col.use_property_split = True
        col.use_property_decorate = False
        col.prop(settings, "seconds")
        col.prop(settings, "style_source")
        if settings.style_source == 'PRESET':
            col.prop(settings, "style", text="Preset")
        else:
            col.prop(settings, "seed")
            col.prop(settings, "amplitude")
        box.operator(COURTSIDE_OT_bake_synthesis.bl_idname, icon='RENDER_ANIMATION')

        row = layout.row(align=True)
        row.operator(COURTSIDE_OT_bake_recording.bl_idname, icon='REC')
        row.operator(COURTSIDE_OT_bake_clip.bl_idname, icon='ACTION')

        if armature is not None:
            strips = bake.baked_strips(armature)
            if strips:
                col = layout.column(align=True)
                col.label(text=f"{bake.TRACK} track: {len(strips)} take(s)", icon='NLA')
                for strip in strips:
                    col.label(text=f"{strip.name}: {strip.frame_start:g}-{strip.frame_end:g}")
        row = layout.row(align=True)
        row.operator(COURTSIDE_OT_export_usd.bl_idname, text="USD", icon='EXPORT')
        row.operator(COURTSIDE_OT_export_exr.bl_idname, text="EXR", icon='TEXTURE')


classes = (COURTSIDE_PG_bake_settings, COURTSIDE_OT_bake_synthesis, COURTSIDE_OT_bake_recording,
           COURTSIDE_OT_bake_clip, COURTSIDE_OT_export_usd, COURTSIDE_OT_export_exr, COURTSIDE_PT_bake)
