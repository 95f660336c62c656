"""`courtside.analyze_clip`: contacts, ball, labels and local phases of library clips (jobs.analysis), one
clip or all of them (from the UI: one clip per timer tick, Esc stops)."""
from __future__ import annotations

import bpy

from ...core.errors import CourtsideError
from ..data import ball, library
from ..jobs.analysis import analyse_entry
from .import_ops import VIEW_EVENTS

# What the last run reported, for scripts and tests (bpy.ops returns only {'FINISHED'}).
last_warnings: list[str] = []
last_infos: list[str] = []
last_errors: list[str] = []




def _clear_reports() -> None:
    for reports in (last_warnings, last_infos, last_errors):
        reports.clear()


def _refresh_view(scene) -> None:
    library.refresh_markers(scene)
    ball.show_only_active_ball(scene)


# -- The operator -------------------------------------------------------------------------------------------

class COURTSIDE_OT_analyze_clip(library.NeedsActiveClip, bpy.types.Operator):
    """Find contacts, reconstruct the ball, label actions and fit local phases for the active clip (or all)"""

    bl_idname = "courtside.analyze_clip"
    bl_label = "Analyse Clip"
    bl_options = {'REGISTER', 'UNDO'}

    # SKIP_SAVE: an option unticked once must not silently stay off (off re-solves and re-keys the ball).
    all_clips: bpy.props.BoolProperty(name="All Clips", description="Analyse every clip in the library",
                                      options={'SKIP_SAVE'})
    use_ball_object: bpy.props.BoolProperty(
        name="Use Ball Object", default=True, options={'SKIP_SAVE'},
        description="When you edited the clip's ball object, its animated location is the ball: contacts and "
                    "labels follow it")

    def _entries(self, context) -> list:
        clips = context.scene.courtside.clips
        return list(clips) if self.all_clips else [library.active_entry(context)]

    def invoke(self, context, event):
        if self.all_clips and context.window is not None and len(context.scene.courtside.clips) > 1:
            return self._start_modal(context)
        return self.execute(context)

    def execute(self, context):
        _clear_reports()
        entries = self._entries(context)
        wm = context.window_manager
        wm.progress_begin(0, len(entries))
        try:
            for done, entry in enumerate(entries):
                self._analyse_one(context, entry)
                wm.progress_update(done + 1)
        finally:
            wm.progress_end()
        return self._finish(context, len(entries))

    def _analyse_one(self, context, entry) -> None:
        try:
            result = analyse_entry(context, entry, self.use_ball_object)
            last_warnings.extend(result.warnings)
            last_infos.extend(result.infos)
        except CourtsideError as error:
            last_errors.append(f"{entry.name}: {error}" if self.all_clips else str(error))

    def _finish(self, context, count: int, cancelled: bool = False):
        _refresh_view(context.scene)
        for info in last_infos:
            self.report({'INFO'}, info)
        for warning in last_warnings:
            self.report({'WARNING'}, warning)
        analysed = count - len(last_errors)
        if last_errors and (analysed == 0 and not cancelled):
            for error in last_errors:
                self.report({'ERROR'}, error)
            return {'CANCELLED'}
        for error in last_errors:  # some clips of a batch failed: the others are done
            self.report({'WARNING'}, f"not analysed: {error}")
        text = "cancelled; " if cancelled else ""
        self.report({'INFO'}, f"Courtside: {text}{analysed} clip(s) analysed")
        return {'FINISHED'}

    # -- modal, for all clips from the UI: one clip per timer tick, Esc stops ----------------------------

    def _start_modal(self, context):
        _clear_reports()
        self._queue = [entry.name for entry in self._entries(context)]
        self._count = 0
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.001, window=context.window)
        wm.progress_begin(0, len(self._queue))
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        if event.type == 'ESC' and event.value == 'PRESS':
            return self._end_modal(context, cancelled=True)
        if event.type != 'TIMER':  # the view can move; nothing else may change data meanwhile
            return {'PASS_THROUGH'} if event.type in VIEW_EVENTS else {'RUNNING_MODAL'}
        if not self._queue:
            return self._end_modal(context)
        name = self._queue.pop(0)
        entry = context.scene.courtside.clips.get(name)
        if entry is not None:
            self._show_status(context, f"Courtside: analysing {name} (Esc to stop)")
            self._analyse_one(context, entry)
        self._count += 1
        context.window_manager.progress_update(self._count)
        return {'RUNNING_MODAL'}

    def _end_modal(self, context, cancelled: bool = False):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        self._show_status(context, None)
        # Clips done before Esc stay analysed (one undo step takes them all back).
        return self._finish(context, self._count, cancelled)

    @staticmethod
    def _show_status(context, text):
        if context.workspace is not None:
            context.workspace.status_text_set(text)


classes = (COURTSIDE_OT_analyze_clip,)
