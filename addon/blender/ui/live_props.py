"""Properties of live synthesis and baking: per armature, per session, per scene.

Per armature (`object.courtside_live`): source (keyboard, gamepad slot, Control Rig) and style
preset (shipped `presets/styles` plus the user's, `data.prefs.user_styles_folder`). The running
session's numbers are on `window_manager.courtside_live` (not saved, not undone), with the "One
Ball" option (`shared_ball`: the characters of the next session share one ball; the first selected
one starts with it). The Bake & Export settings are `scene.courtside_bake` (saved with the scene).
"""
from __future__ import annotations

import bpy

from ...core import styles as core_styles
from ...core.errors import CourtsideError
from ...core.runtime.settings import ControllerSettings
from ..data.control_rig import is_control_rig
from ..data.prefs import user_styles_folder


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
    return is_control_rig(obj)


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
    root_follow: bpy.props.FloatProperty(
        name="Follow Stick", default=ControllerSettings.root_follow, min=0.0, max=1.0, subtype='FACTOR',
        description="How much of its gap to the commanded velocity the root closes each frame "
                    "(0: the network's own root motion, slower to start and stop)")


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
    style: bpy.props.EnumProperty(name="Style Preset", items=style_items,
                                  description="Noise-seed style preset of the synthesis")
    seed: bpy.props.IntProperty(name="Seed", default=1, min=0)
    amplitude: bpy.props.FloatProperty(name="Amplitude", default=0.5, min=0.0, max=core_styles.MAX_AMPLITUDE)

    @classmethod
    def register(cls):
        bpy.types.Scene.courtside_bake = bpy.props.PointerProperty(type=cls)

    @classmethod
    def unregister(cls):
        del bpy.types.Scene.courtside_bake


classes = (COURTSIDE_PG_live_character, COURTSIDE_PG_live_status, COURTSIDE_PG_bake_settings)


def register_properties():
    bpy.types.Object.courtside_live = bpy.props.PointerProperty(type=COURTSIDE_PG_live_character)
    bpy.types.WindowManager.courtside_live = bpy.props.PointerProperty(type=COURTSIDE_PG_live_status)


def unregister_properties():
    del bpy.types.WindowManager.courtside_live
    del bpy.types.Object.courtside_live
