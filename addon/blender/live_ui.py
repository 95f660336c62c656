"""The "Live" panel: per-armature control source and style preset, start / stop / record, ms per step;
`courtside.save_style_preset` writes a user style preset.

Per armature (`object.courtside_live`): source (keyboard, gamepad slot, Control Rig) and style
preset (shipped `presets/styles` plus the user's). The running session's numbers are on
`window_manager.courtside_live` (not saved, not undone), with the "One Ball" option (`shared_ball`:
the characters of the next session share one ball; the first selected one starts with it).
User style presets live in `<extension user folder>/styles` when installed as an extension, else in
the preferences' folder, else in `<temp>/courtside-styles` (from the source tree).
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import bpy

from ..core import styles as core_styles
from ..core.errors import CourtsideError
from . import control_rig, live_ops, network_ui, prefs
from .panels import SidebarPanel


def user_styles_folder(create: bool = False) -> Path:
    base = ""
    try:
        base = bpy.utils.extension_path_user(prefs.ADDON_ID, path="styles", create=create)
    except (ValueError, AttributeError):  # "addon" from the source tree is no extension
        base = ""
    if not base:
        configured = getattr(prefs.get_prefs(), "user_presets_folder", "")
        base = str(Path(bpy.path.abspath(configured)) / "styles") if configured else \
            str(Path(tempfile.gettempdir()) / "courtside-styles")
    path = Path(base)
    if create:
        path.mkdir(parents=True, exist_ok=True)
    return path


_STYLE_ITEMS: list = []


def style_items(self, context):
    """Shipped + user style presets, "steady" first (kept alive in a module list, as Blender needs)."""
    global _STYLE_ITEMS
    try:
        found = core_styles.load_styles(user_styles_folder())
    except CourtsideError:
        found = core_styles.load_styles()
    names = sorted(found, key=lambda n: (n != "steady", n))
    _STYLE_ITEMS = [(n, n, found[n].description or f"seed {found[n].seed}, amplitude {found[n].amplitude:g}")
                    for n in names] or [('NONE', "steady", "")]
    return _STYLE_ITEMS


def _rig_poll(self, obj):
    return control_rig.is_control_rig(obj)


class COURTSIDE_PG_live_character(bpy.types.PropertyGroup):
    source: bpy.props.EnumProperty(name="Control", default='KEYBOARD', items=[
        ('KEYBOARD', "Keyboard", "WASD move, Q / E turn, Shift sprint, arrows dribble, Space shoot", 'KEYINGSET', 0),
        ('GAMEPAD', "Gamepad", "A gamepad slot (hidapi)", 'EVENT_A', 1),
        ('RIG', "Control Rig", "The keyed channels of a Control Rig empty", 'EMPTY_ARROWS', 2)])
    gamepad_slot: bpy.props.IntProperty(name="Pad Slot", default=0, min=0, max=7,
                                        description="Gamepad slot (0 = player 1)")
    rig: bpy.props.PointerProperty(name="Control Rig", type=bpy.types.Object, poll=_rig_poll)
    style: bpy.props.EnumProperty(name="Style", items=style_items,
                                  description="Noise-seed style preset of this character")


class COURTSIDE_PG_live_status(bpy.types.PropertyGroup):
    running: bpy.props.BoolProperty(name="Running")
    recording: bpy.props.BoolProperty(name="Recording")
    recorded: bpy.props.IntProperty(name="Recorded Frames")
    ms_total: bpy.props.FloatProperty(name="ms / Step", precision=2)
    ms_input: bpy.props.FloatProperty(name="Input ms", precision=2)
    ms_network: bpy.props.FloatProperty(name="Network ms", precision=2)
    ms_pose: bpy.props.FloatProperty(name="Pose ms", precision=2)
    status: bpy.props.StringProperty(name="Status")
    shared_ball: bpy.props.BoolProperty(
        name="One Ball", default=False,
        description="The characters share one ball: the first starts with it, the others defend and steal it (F)")


class COURTSIDE_OT_save_style_preset(bpy.types.Operator):
    """Save a style (noise seed and amplitude) as a user style preset"""

    bl_idname = "courtside.save_style_preset"
    bl_label = "Save Style Preset"
    bl_options = {'REGISTER'}

    name: bpy.props.StringProperty(name="Name", default="my_style")
    seed: bpy.props.IntProperty(name="Seed", default=1, min=0)
    amplitude: bpy.props.FloatProperty(name="Amplitude", default=0.5, min=0.0, max=core_styles.MAX_AMPLITUDE)
    blending: bpy.props.BoolProperty(name="Blend Seeds", description="Blend to a new random seed every period")
    period_s: bpy.props.FloatProperty(name="Period", default=3.0, min=0.1, unit='TIME_ABSOLUTE')
    blend_s: bpy.props.FloatProperty(name="Blend", default=1.0, min=0.05, unit='TIME_ABSOLUTE')
    description: bpy.props.StringProperty(name="Description")
    folder: bpy.props.StringProperty(name="Folder", subtype='DIR_PATH', options={'SKIP_SAVE'},
                                     description="Where to write (empty: the user style folder)")

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        data = {"name": self.name.strip(), "seed": self.seed, "amplitude": round(self.amplitude, 6),
                "blending": {"period_s": self.period_s, "blend_s": self.blend_s} if self.blending else None,
                "description": self.description}
        try:
            style = core_styles.style_from_json(data, "the new preset")
        except CourtsideError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        folder = Path(bpy.path.abspath(self.folder)) if self.folder else user_styles_folder(create=True)
        try:
            path = core_styles.save_style(style, folder)  # a safe file name from the typed name
        except OSError as error:
            self.report({'ERROR'}, f"cannot write the style preset: {error}")
            return {'CANCELLED'}
        except CourtsideError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        self.report({'INFO'}, f"Saved style preset '{style.name}' to {path}")
        return {'FINISHED'}


def step_time_text(status) -> str:
    """The last session's mean step time; before any step ran there is no number to show."""
    if status.ms_total <= 0.0:
        return "Step time: not run yet"
    return (f"{status.ms_total:.1f} ms/step (input {status.ms_input:.1f}, network "
            f"{status.ms_network:.1f}, pose {status.ms_pose:.1f})")


class COURTSIDE_PT_live(SidebarPanel, bpy.types.Panel):
    bl_idname = "COURTSIDE_PT_live"
    bl_label = "Live"

    def draw(self, context):
        layout = self.layout
        text, icon = network_ui.network_status(context.scene)
        layout.label(text=f"Network: {text}", icon=icon)
        armatures = [o for o in context.selected_objects if o.type == 'ARMATURE']
        if not armatures:
            layout.label(text="Select the armature(s) to drive", icon='INFO')
        for obj in armatures:
            box = layout.box()
            box.label(text=obj.name, icon='ARMATURE_DATA')
            live = obj.courtside_live
            col = box.column(align=True)
            col.prop(live, "source", text="")
            if live.source == 'GAMEPAD':
                col.prop(live, "gamepad_slot")
            elif live.source == 'RIG':
                col.prop(live, "rig", text="")
            col.prop(live, "style")
        row = layout.row(align=True)
        row.operator(control_rig.COURTSIDE_OT_add_control_rig.bl_idname, icon='EMPTY_ARROWS')
        row.operator(control_rig.COURTSIDE_OT_load_control_preset.bl_idname, text="Preset", icon='PRESET')
        layout.operator(COURTSIDE_OT_save_style_preset.bl_idname, icon='FILE_TICK')
        status = context.window_manager.courtside_live
        row = layout.row()
        row.enabled = live_ops.active_session() is None
        row.prop(status, "shared_ball")
        row = layout.row(align=True)
        if live_ops.active_session() is None:
            row.operator(live_ops.COURTSIDE_OT_live_start.bl_idname, icon='PLAY')
        else:
            row.operator(live_ops.COURTSIDE_OT_live_stop.bl_idname, icon='SNAP_FACE')
            row.operator(live_ops.COURTSIDE_OT_live_record.bl_idname,
                         text="Pause" if status.recording else "Record", icon='REC', depress=status.recording)
        layout.operator("courtside.bake_recording", icon='ACTION')
        col = layout.column(align=True)
        col.enabled = False
        col.label(text=step_time_text(status))
        if status.recorded:
            col.label(text=f"{status.recorded} frames recorded")
        if status.status:
            col.label(text=status.status)


classes = (COURTSIDE_PG_live_character, COURTSIDE_PG_live_status, COURTSIDE_OT_save_style_preset,
           COURTSIDE_PT_live)


def register_properties():
    bpy.types.Object.courtside_live = bpy.props.PointerProperty(type=COURTSIDE_PG_live_character)
    bpy.types.WindowManager.courtside_live = bpy.props.PointerProperty(type=COURTSIDE_PG_live_status)


def unregister_properties():
    del bpy.types.WindowManager.courtside_live
    del bpy.types.Object.courtside_live
