"""`courtside.import_clips`: mocap files (or a folder of them) into the clip library.

execute() runs the whole ImportJob at once (scripts, background mode, the command line); from the
UI, invoke() opens the file browser and the job then runs one step per timer tick, with progress,
and ESC cancels (and rolls back).
"""
from __future__ import annotations

from pathlib import Path

import bpy

from ...core.errors import CourtsideError
from ...core.library import BLENDER_MOCAP_EXTENSIONS, find_mocap
from ..data import prefs
from ..jobs.import_job import ImportJob
from .reporting import reports_errors

# The last job the operator ran (finished, failed or cancelled): its summaries and warnings, for
# callers of bpy.ops that need more than {'FINISHED'} (the command line prints its table from it).
last_job: ImportJob | None = None

# Events passed on to Blender while the modal import runs, so the view can still be moved.
VIEW_EVENTS = {'MOUSEMOVE', 'INBETWEEN_MOUSEMOVE', 'MIDDLEMOUSE', 'WHEELUPMOUSE', 'WHEELDOWNMOUSE',
                'TRACKPADPAN', 'TRACKPADZOOM'}


class COURTSIDE_OT_import_clips(bpy.types.Operator):
    """Import BVH / FBX motion capture files into the Courtside clip library"""

    bl_idname = "courtside.import_clips"
    bl_label = "Import Clips"
    bl_options = {'REGISTER', 'UNDO'}

    files: bpy.props.CollectionProperty(type=bpy.types.OperatorFileListElement,
                                        options={'HIDDEN', 'SKIP_SAVE'})
    directory: bpy.props.StringProperty(subtype='DIR_PATH', options={'HIDDEN', 'SKIP_SAVE'})
    filepath: bpy.props.StringProperty(subtype='FILE_PATH', options={'HIDDEN', 'SKIP_SAVE'})
    filter_glob: bpy.props.StringProperty(default="*.bvh;*.fbx;*.npz;*.csv;*.json", options={'HIDDEN'})
    remove_tpose: bpy.props.BoolProperty(
        name="Remove T-pose", default=True,
        description="Drop the calibration pose at the start or end of a clip when one is found")
    write_sidecars: bpy.props.BoolProperty(
        name="Write Sidecars", default=True,
        description="Create a .courtside.json sidecar for each clip that has none (skipped in read-only folders)")
    skip_bad_files: bpy.props.BoolProperty(
        name="Skip Bad Files", default=False,
        description="Import the good files of a batch and warn about the others, instead of importing none")
    use_modal: bpy.props.BoolProperty(options={'HIDDEN', 'SKIP_SAVE'})

    @classmethod
    def poll(cls, context):
        return context.scene is not None and hasattr(context.scene, "courtside")

    def selected_paths(self) -> list[Path]:
        """The files chosen: `files` (names in `directory`, or absolute), else `filepath`, else every
        mocap file in `directory`."""
        directory = bpy.path.abspath(self.directory) if self.directory else ""
        names = [f.name for f in self.files if f.name]
        if names:
            return [Path(directory, name) for name in names]
        if self.filepath:
            path = Path(bpy.path.abspath(self.filepath))
            return find_mocap([path], BLENDER_MOCAP_EXTENSIONS)
        if directory and Path(directory).is_dir():
            return find_mocap([directory], BLENDER_MOCAP_EXTENSIONS)
        return []

    def invoke(self, context, event):
        self.use_modal = True
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    @reports_errors
    def execute(self, context):
        global last_job
        try:
            job = ImportJob(context, self.selected_paths(), remove_tpose=self.remove_tpose,
                            write_sidecars=self.write_sidecars, skip_bad_files=self.skip_bad_files,
                            sidecar_folder=prefs.sidecar_folder(context))
        except CourtsideError as error:
            where = f" in {self.directory}" if self.directory else ""
            raise CourtsideError(f"{error}{where}") from None
        last_job = job
        if self.use_modal and context.window is not None:
            return self._start_modal(context, job)
        job.run(context)
        self._report_done(job)
        return {'FINISHED'}

    # -- modal (from the UI) -------------------------------------------------------------------

    def _start_modal(self, context, job):
        self._job = job
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.001, window=context.window)
        wm.progress_begin(0, 1000)
        wm.modal_handler_add(self)
        self._show_status(context, job.status)
        return {'RUNNING_MODAL'}

    @reports_errors
    def modal(self, context, event):
        if event.type == 'ESC' and event.value == 'PRESS':
            self.cancel(context)
            self.report({'WARNING'}, "Clip import cancelled; nothing was imported")
            return {'CANCELLED'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'} if event.type in VIEW_EVENTS else {'RUNNING_MODAL'}
        try:
            done = self._job.step(context)  # a failure has rolled back already
        except Exception:
            self._end_modal(context)
            raise
        context.window_manager.progress_update(int(1000 * self._job.progress))
        if done:
            self._end_modal(context)
            self._report_done(self._job)
            return {'FINISHED'}
        self._show_status(context, f"{self._job.status}  (Esc to cancel)")
        return {'RUNNING_MODAL'}

    def cancel(self, context):
        """ESC, or Blender ending the operator (window closed): roll back."""
        self._job.rollback(context)
        self._end_modal(context)

    def _end_modal(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        self._show_status(context, None)

    @staticmethod
    def _show_status(context, text):
        if context.workspace is not None:
            context.workspace.status_text_set(text)
        if context.area is not None:
            context.area.header_text_set(text)

    # -- results -------------------------------------------------------------------------------

    def _report_done(self, job: ImportJob):
        for warning in job.warnings:
            self.report({'WARNING'}, warning)
        frames = sum(item.clip.frames for item in job.built)
        self.report({'INFO'}, f"Imported {len(job.built)} clip(s), {frames} frames, in {job.seconds:.2f} s")


classes = (COURTSIDE_OT_import_clips,)
