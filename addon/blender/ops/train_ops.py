"""`courtside.train_network`: train a network on the clip library, in a subprocess; `courtside.cancel_training`.

The work is a `TrainingSession` (jobs/training.py, no bpy): the trainer runs in the "Trainer
Python" (preferences) through the add-on's launcher, so Blender itself never imports torch.
From the UI, invoke() starts it and a modal timer polls it (every 0.1 s: it only drains the lines
the reader threads queued, so Blender stays responsive; other events pass through), copies its
progress to `window_manager.courtside_training` and redraws the Network panel; ESC or the Cancel
button stops it, keeping the last checkpoint. execute() (scripts, background Blender) waits for
the run. When the run finishes its bundle is loaded as the scene's network (data.network); a failure
reports the trainer's own `error:` message.

Run folder: the settings' (or the operator's) when given, else `<extension user folder>/runs/<scene>-
<hash of the clip files>`; not installed as an extension (source tree, tests): the temp folder.
"""
from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

import bpy

from ...core.errors import CourtsideError
from ...core.train_presets import PRESETS, estimate_seconds, rows_for
from ..data import prefs
from ..data.network import load_into_scene
from ..jobs.training import CANCELLED, FAILED, FINISHED, RUNNING, TrainingProgress, TrainingSession, checkpoint_info
from .reporting import reports_errors

TIMER_S = 0.1
_session: TrainingSession | None = None  # the running session, or the last one (for scripts and tests)


def last_session() -> TrainingSession | None:
    return _session


def active_session() -> TrainingSession | None:
    """The session that is running now, if any (one at a time)."""
    return _session if _session is not None and _session.running else None


# -- what to train on, and where -------------------------------------------------------------------------

def library_clips(scene) -> tuple[list[str], list[str]]:
    """(BVH files of the clip library, names of the clips the trainer cannot read yet)."""
    paths, skipped, seen = [], [], set()
    for entry in scene.courtside.clips:
        path = bpy.path.abspath(entry.filepath) if entry.filepath else ""
        if not path.lower().endswith(".bvh"):
            skipped.append(entry.name)
            continue
        key = os.path.realpath(path)
        if key not in seen:
            seen.add(key)
            paths.append(path)
    return paths, skipped


def estimate(scene) -> tuple[float, int]:
    """(seconds, dataset rows) a run with the scene's training settings is expected to take on its
    BVH clips (`core.train_presets.estimate_seconds`: one CPU thread, calibrated on this project's
    2-core machine; a guide only)."""
    settings = scene.courtside.training
    seconds = sum(float(entry.duration) for entry in scene.courtside.clips
                  if entry.filepath and entry.filepath.lower().endswith(".bvh"))
    rows = rows_for(seconds)
    values = dict(PRESETS.get(settings.preset.lower(), {}))
    values.update(epochs=settings.epochs, control_epochs=settings.control_epochs, experts=settings.experts,
                  hidden=(settings.hidden, settings.hidden), balance_share=round(settings.balance_share, 4))
    return estimate_seconds(values, rows), rows


def run_name(scene_name: str, paths) -> str:
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", scene_name).strip("._") or "scene"
    digest = hashlib.sha1("\n".join(sorted(os.path.realpath(p) for p in paths)).encode("utf-8")).hexdigest()
    return f"{slug}-{digest[:8]}"


def run_folder(context, override: str = "", create: bool = True) -> Path:
    if override:
        return Path(bpy.path.abspath(override))
    settings = context.scene.courtside.training
    if settings.run_folder:
        return Path(bpy.path.abspath(settings.run_folder))
    paths, _ = library_clips(context.scene)
    return prefs.runs_root(create) / run_name(context.scene.name, paths)


def session_for_scene(context, *, run_folder_override: str = "", resume: bool = False,
                      start_over: bool = False) -> TrainingSession:
    """A session (not started) for the scene's clip library and training settings."""
    paths, skipped = library_clips(context.scene)
    if not paths:
        if skipped:
            raise CourtsideError(f"the clip library has no BVH clips to train on ({len(skipped)} FBX clip(s): "
                                 "the trainer reads BVH files)")
        raise CourtsideError("the clip library is empty: import clips first")
    settings = context.scene.courtside.training
    session = TrainingSession(
        paths, run_folder(context, run_folder_override), python=prefs.trainer_python(context),
        sidecar_folder=prefs.sidecar_folder(context), epochs=settings.epochs,
        control_epochs=settings.control_epochs, experts=settings.experts, hidden=settings.hidden,
        seed=settings.seed, device=settings.device, threads=settings.threads or None,
        balance_share=round(settings.balance_share, 4) or None, float16=settings.float16,  # (float32: 0.12 not 0.11999)
        resume=resume, start_over=start_over,
        extra_args=() if settings.preset == 'CUSTOM' or resume else
        ("--preset", settings.preset.lower()) + (() if settings.float16 else ("--no-float16",)))
    session.skipped = skipped
    return session


# -- progress into properties -------------------------------------------------------------------------------

def apply_progress(props, progress: TrainingProgress, run_dir=None) -> None:
    """Copy a session's progress into `window_manager.courtside_training` (main thread)."""
    props.state = progress.state
    props.phase = progress.phase
    props.status = progress.status
    props.step = progress.step
    props.total_steps = progress.total_steps
    props.epoch = progress.epoch
    props.epochs = progress.epochs
    props.loss = -1.0 if progress.loss is None else progress.loss
    props.val_loss = -1.0 if progress.val_loss is None else progress.val_loss
    props.eta_s = -1.0 if progress.eta_s is None else progress.eta_s
    props.seconds = progress.seconds
    props.fraction = progress.fraction
    props.error = progress.error or ""
    if run_dir is not None:
        props.run_folder = str(run_dir)


def _redraw(context) -> None:
    for window in context.window_manager.windows:
        screen = window.screen
        for area in (screen.areas if screen is not None else ()):
            if area.type == 'VIEW_3D':
                area.tag_redraw()


def _drain() -> float | None:
    """App timer after the modal operator was cut off (file loaded, window closed): let the
    cancelled trainer end and reap it. No bpy data here."""
    session = _session
    if session is None or not session.running:
        return None
    session.poll()
    return 0.2 if session.running else None


def stop_training() -> None:
    """Unregistering: stop a running trainer."""
    if bpy.app.timers.is_registered(_drain):
        bpy.app.timers.unregister(_drain)
    session = active_session()
    if session is not None:
        session.cancel()
        session.wait(timeout=10)


def duration(seconds: float) -> str:
    seconds = int(round(max(seconds, 0)))
    if seconds >= 3600:
        return f"{seconds // 3600} h {seconds // 60 % 60:02d} min"
    return f"{seconds // 60} min {seconds % 60:02d} s" if seconds >= 60 else f"{seconds} s"


# -- the operators ------------------------------------------------------------------------------------------

class COURTSIDE_OT_train_network(bpy.types.Operator):
    """Train a motion network on the clips of the clip library (in a separate Python with PyTorch) and load it"""

    bl_idname = "courtside.train_network"
    bl_label = "Train Network"
    bl_options = {'REGISTER'}

    resume: bpy.props.BoolProperty(name="Resume", options={'SKIP_SAVE'},
                                   description="Continue from the run folder's checkpoint")
    start_over: bpy.props.BoolProperty(name="Start Over", options={'SKIP_SAVE'},
                                       description="Discard the run folder's checkpoint and train from scratch")
    run_folder: bpy.props.StringProperty(name="Run Folder", subtype='DIR_PATH', options={'SKIP_SAVE'},
                                         description="Run folder for this run (empty: the training settings')")
    use_modal: bpy.props.BoolProperty(options={'HIDDEN', 'SKIP_SAVE'})

    @classmethod
    def poll(cls, context):
        if context.scene is None or not hasattr(context.scene, "courtside"):
            return False
        if active_session() is not None:
            cls.poll_message_set("A training run is in progress")
            return False
        return True

    def invoke(self, context, event):
        self.use_modal = True
        return self.execute(context)

    @reports_errors
    def execute(self, context):
        global _session
        props = context.window_manager.courtside_training
        try:
            session = session_for_scene(context, run_folder_override=self.run_folder, resume=self.resume,
                                        start_over=self.start_over)
            session.start()
        except CourtsideError as error:
            apply_progress(props, TrainingProgress(state=FAILED, error=str(error), status="failed"))
            raise
        _session = session
        apply_progress(props, session.progress, session.run_dir)
        if session.skipped:
            self.report({'WARNING'}, f"not used for training (not BVH): {', '.join(session.skipped)}")
        if self.use_modal and context.window is not None:
            self._session = session
            wm = context.window_manager
            self._timer = wm.event_timer_add(TIMER_S, window=context.window)
            wm.modal_handler_add(self)
            return {'RUNNING_MODAL'}
        try:
            session.wait(on_progress=lambda progress: apply_progress(props, progress))
        except BaseException:  # Ctrl+C in the terminal: stop the trainer too
            session.cancel()
            session.wait(timeout=10)
            raise
        return self._finish(context, session)

    @reports_errors
    def modal(self, context, event):
        session = self._session
        if event.type == 'ESC' and event.value == 'PRESS':
            session.cancel()
            return {'RUNNING_MODAL'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        progress = session.poll()
        apply_progress(context.window_manager.courtside_training, progress)
        _redraw(context)
        if session.running:
            return {'PASS_THROUGH'}
        self._end_modal(context)
        return self._finish(context, session)

    def cancel(self, context):
        """Blender ends the operator (file loaded, window closed): stop the trainer, reap it later."""
        self._session.cancel()
        self._end_modal(context)
        if not bpy.app.timers.is_registered(_drain):
            bpy.app.timers.register(_drain, first_interval=0.2, persistent=True)

    def _end_modal(self, context):
        if getattr(self, "_timer", None) is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None

    def _finish(self, context, session: TrainingSession):
        progress = session.progress
        apply_progress(context.window_manager.courtside_training, progress)
        _redraw(context)
        if progress.state == FINISHED:
            try:
                bundle = load_into_scene(context, progress.bundle, clips=[Path(c).stem for c in session.clips])
            except CourtsideError as error:
                raise CourtsideError(f"the network was trained but could not be loaded: {error}") from None
            self.report({'INFO'}, f"Trained {bundle.path.name} in {duration(progress.seconds)} "
                                  f"({progress.step} steps) and loaded it")
            return {'FINISHED'}
        if progress.state == CANCELLED:
            info = checkpoint_info(session.run_dir)
            if info and info["epochs_done"]:
                self.report({'WARNING'}, f"Training cancelled; the checkpoint after epoch {info['epochs_done']} "
                                         f"is kept: Resume continues it")
            else:
                self.report({'WARNING'}, "Training cancelled before the first epoch ended; nothing was saved")
            return {'CANCELLED'}
        self.report({'ERROR'}, progress.error or "training failed")
        return {'CANCELLED'}


class COURTSIDE_OT_cancel_training(bpy.types.Operator):
    """Stop the running training; its last checkpoint is kept, so Resume continues it"""

    bl_idname = "courtside.cancel_training"
    bl_label = "Cancel Training"
    bl_options = {'REGISTER'}

    @classmethod
    def poll(cls, context):
        return active_session() is not None

    def execute(self, context):
        session = active_session()
        if session is None:
            return {'CANCELLED'}
        session.cancel()
        context.window_manager.courtside_training.status = "cancelling"
        return {'FINISHED'}


classes = (COURTSIDE_OT_train_network, COURTSIDE_OT_cancel_training)

__all__ = ["COURTSIDE_OT_train_network", "COURTSIDE_OT_cancel_training", "TrainingSession", "RUNNING",
           "active_session", "last_session", "session_for_scene", "run_folder", "apply_progress", "duration"]
