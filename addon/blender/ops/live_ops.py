"""The live operators: `courtside.live_start` (modal, a 30 Hz window timer, ESC / right click to stop),
`courtside.live_stop`, `courtside.live_record`, `courtside.save_style_preset`; baking a recording is
`courtside.bake_recording` (bake_ops).

The modal operator only polls input, ticks the `LiveSession` (which calls `Controller.step` and writes
the pose) and shows the timing; everything else is in `jobs.live`, which the tests drive headless.
"""
from __future__ import annotations

import time
from pathlib import Path

import bpy

from ...core import styles as core_styles
from ...core.errors import CourtsideError
from ...core.frame_clock import FrameClock
from ...core.runtime.settings import ControllerSettings
from ..data import prefs
from ..data.network import default_network_path, scene_bundle
from ..jobs import live as live_session
from ..jobs.live import Character, LiveSession
from .reporting import reports_errors

# Keys the live session uses (Blender event types); every other key passes through to Blender.
LIVE_KEYS = frozenset({
    "W", "A", "S", "D", "Q", "E", "R", "T", "H", "F", "SPACE",
    "UP_ARROW", "DOWN_ARROW", "LEFT_ARROW", "RIGHT_ARROW",
    "LEFT_SHIFT", "RIGHT_SHIFT", "LEFT_CTRL", "RIGHT_CTRL",
})
STOP_KEYS = frozenset({"ESC", "RIGHTMOUSE"})
RECORD_KEY = "R"  # with Shift

_state = {"session": None, "last": None, "stop": False}


def active_session() -> LiveSession | None:
    session = _state["session"]
    return session if session is not None and session.running else None


def last_session() -> LiveSession | None:
    """The running session, else the one that ran last (its recording can still be baked)."""
    return _state["session"] or _state["last"]


def _armatures(context):
    return [o for o in context.selected_objects if o.type == 'ARMATURE']


def characters_from_context(context) -> list[Character]:
    from .retarget_ops import bone_map_of  # noqa: PLC0415 - retarget_ops -> bake_ops -> this module

    out = []
    for obj in _armatures(context):
        # The rows the user set in the Retarget panel drive a character of another skeleton;
        # without rows the session maps it from the bone names itself.
        retarget = getattr(obj, "courtside_retarget", None)
        bone_map = bone_map_of(obj) if retarget is not None and len(retarget.rows) else None
        live = getattr(obj, "courtside_live", None)
        if live is None:
            out.append(Character(obj, bone_map=bone_map))
            continue
        style = live.style if live.style not in ("", "NONE") else None
        out.append(Character(obj, source=live.source, gamepad_slot=live.gamepad_slot, rig=live.rig, style=style,
                             bone_map=bone_map))
    return out


def start_session(context) -> LiveSession:
    if active_session() is not None:
        raise CourtsideError("a live session is already running (ESC stops it)")
    status = context.window_manager.courtside_live
    session = LiveSession(scene_bundle(context), characters_from_context(context), scene=context.scene,
                          user_styles=prefs.user_styles_folder(), shared_ball=status.shared_ball,
                          settings=ControllerSettings(root_follow=status.root_follow))
    session.start()
    _state.update(session=session, stop=False)
    return session


def _set_header(context, text) -> None:
    area = getattr(context, "area", None)
    if area is not None:
        try:
            area.header_text_set(text)
        except (AttributeError, RuntimeError):
            pass
    workspace = getattr(context, "workspace", None)
    if workspace is not None:
        try:
            workspace.status_text_set(text)
        except (AttributeError, RuntimeError, TypeError):
            pass


def _publish(context, session) -> None:
    wm = getattr(context, "window_manager", None)
    props = getattr(wm, "courtside_live", None) if wm is not None else None
    if props is None:
        return
    i, c, p = session.mean_ms()
    props.ms_input, props.ms_network, props.ms_pose = i, c, p
    props.ms_total = i + c + p
    props.status = session.status
    props.recording = session.recording
    props.recorded = len(session.recordings[0]) if session.recordings else 0
    props.running = session.running


class COURTSIDE_OT_live_start(bpy.types.Operator):
    """Drive the selected armatures live with the network (keyboard, gamepad or Control Rig); ESC stops"""

    bl_idname = "courtside.live_start"
    bl_label = "Start Live"
    bl_options = {'REGISTER'}  # the live run itself is not undoable; baking the recording is

    @classmethod
    def poll(cls, context):
        if context.scene is None or not hasattr(context.scene, "courtside"):
            return False
        if active_session() is not None:
            cls.poll_message_set("A live session is already running")
            return False
        if not _armatures(context):
            cls.poll_message_set("Select the armature(s) to drive")
            return False
        network = context.scene.courtside.network
        if not (network.filepath or network.is_default) and default_network_path() is None:
            cls.poll_message_set("Load a network first")
            return False
        return True

    @reports_errors
    def invoke(self, context, event):
        self._session = start_session(context)
        wm = context.window_manager
        # The timer only wakes the loop; the clock says how many 1/30 s steps the real time owes,
        # so a lagging Blender catches up instead of playing (and recording) in slow motion.
        self._clock = FrameClock(live_session.STEP_S)
        self._clock.start(self._now())
        self._timer = wm.event_timer_add(live_session.STEP_S, window=context.window)
        wm.modal_handler_add(self)
        _set_header(context, self._session.header_text())
        _publish(context, self._session)
        return {'RUNNING_MODAL'}

    @reports_errors
    def execute(self, context):  # from a script or a test: start without the modal loop
        start_session(context)
        return {'FINISHED'}

    @staticmethod
    def _now() -> float:
        return time.perf_counter()

    def modal(self, context, event):
        session = self._session
        if _state["stop"] or not session.running:
            return self._finish(context)
        kind, value = event.type, event.value
        if kind in STOP_KEYS and value == 'PRESS':
            return self._finish(context)
        if kind == 'TIMER':
            if getattr(event, "timer", None) not in (None, self._timer) and self._timer is not None:
                return {'PASS_THROUGH'}  # another operator's timer
            steps = self._clock.advance(self._now())
            if steps == 0:
                return {'PASS_THROUGH'}
            try:
                for _ in range(steps):
                    session.tick(live_session.STEP_S)
            except Exception as error:  # noqa: BLE001 - a live run must end cleanly, with a report
                self.report({'ERROR'}, f"Live session stopped: {error}")
                return self._finish(context)
            _set_header(context, session.header_text())
            _publish(context, session)
            area = getattr(context, "area", None)
            if area is not None:
                area.tag_redraw()
            return {'PASS_THROUGH'}
        if kind == RECORD_KEY and getattr(event, "shift", False):
            if value == 'PRESS':
                self.report({'INFO'}, "Recording" if session.toggle_record() else "Recording paused")
            return {'RUNNING_MODAL'}
        if kind in LIVE_KEYS and value in ('PRESS', 'RELEASE'):
            session.key_event(kind, value == 'PRESS')
            return {'RUNNING_MODAL'}
        return {'PASS_THROUGH'}

    def _finish(self, context):
        session = self._session
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None
        session.stop()
        _state.update(session=None, last=session, stop=False)
        _set_header(context, None)
        _publish(context, session)
        recorded = len(session.recordings[0]) if session.recordings else 0
        extra = f", {recorded} frames recorded (Bake Recording keeps them)" if recorded else ""
        self.report({'INFO'}, f"Live session stopped after {session.ticks} steps, "
                              f"{session.describe_timing()}{extra}")
        return {'CANCELLED'}


def stop_live() -> None:
    """Stop the running session now (also used on unregister)."""
    session = _state["session"]
    _state["stop"] = True
    if session is not None and session.running:
        session.stop()
        _state.update(last=session)


class COURTSIDE_OT_live_stop(bpy.types.Operator):
    """Stop the live session and restore the armatures' Actions and poses"""

    bl_idname = "courtside.live_stop"
    bl_label = "Stop Live"
    bl_options = {'REGISTER'}

    @classmethod
    def poll(cls, context):
        return active_session() is not None

    def execute(self, context):
        session = active_session()
        stop_live()
        _publish(context, session)
        return {'FINISHED'}


class COURTSIDE_OT_live_record(bpy.types.Operator):
    """Start or pause recording the live session's frames (Shift R while live)"""

    bl_idname = "courtside.live_record"
    bl_label = "Record"
    bl_options = {'REGISTER'}

    @classmethod
    def poll(cls, context):
        return active_session() is not None

    def execute(self, context):
        session = active_session()
        self.report({'INFO'}, "Recording" if session.toggle_record() else "Recording paused")
        _publish(context, session)
        return {'FINISHED'}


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

    @reports_errors
    def execute(self, context):
        data = {"name": self.name.strip(), "seed": self.seed, "amplitude": round(self.amplitude, 6),
                "blending": {"period_s": self.period_s, "blend_s": self.blend_s} if self.blending else None,
                "description": self.description}
        style = core_styles.style_from_json(data, "the new preset")
        folder = Path(bpy.path.abspath(self.folder)) if self.folder else prefs.user_styles_folder(create=True)
        try:
            path = core_styles.save_style(style, folder)  # a safe file name from the typed name
        except OSError as error:
            raise CourtsideError(f"cannot write the style preset: {error}") from None
        self.report({'INFO'}, f"Saved style preset '{style.name}' to {path}")
        return {'FINISHED'}


classes = (COURTSIDE_OT_live_start, COURTSIDE_OT_live_stop, COURTSIDE_OT_live_record, COURTSIDE_OT_save_style_preset)
