"""The Network panel (the loaded network, load buttons) and its Training child (settings, progress, cancel)."""
from __future__ import annotations

import textwrap

import bpy

from ...core.train_presets import describe_estimate
from ..data.network import default_network_path, network_path, network_status
from ..jobs.training import CANCELLED, FAILED, FINISHED, checkpoint_info
from ..ops import network_ops, train_ops
from .panels import SidebarPanel


class COURTSIDE_PT_network(SidebarPanel, bpy.types.Panel):
    bl_idname = "COURTSIDE_PT_network"
    bl_label = "Network"

    def draw(self, context):
        layout = self.layout
        network = context.scene.courtside.network
        col = layout.column(align=True)
        col.operator(network_ops.COURTSIDE_OT_load_network.bl_idname, text="Load Network...", icon='FILE_FOLDER')
        if default_network_path() is not None:
            col.operator(network_ops.COURTSIDE_OT_load_default_network.bl_idname, icon='PRESET')
        if not network.filepath and not network.is_default:
            text, icon = network_status(context.scene)
            layout.label(text=text, icon=icon)
            return
        box = layout.box()
        col = box.column(align=True)
        title = f"{network.name} (default)" if network.is_default else network.name
        col.label(text=title, icon='NETWORK_DRIVE')
        col.label(text=f"{network.experts} experts, hidden {network.hidden}")
        col.label(text=f"{network.inputs} inputs, {network.outputs} outputs, gating {network.gating_inputs}")
        col.label(text=f"Trained on: {network.clips or 'clips unknown'}")
        dataset = f"dataset {network.dataset_hash[:12]}" if network.dataset_hash else "dataset unknown"
        col.label(text=f"{dataset}, {network.dataset_rows} rows, {network.bones} bones")
        extra = ", control model" if network.has_control_model else ""
        col.label(text=f"{network.size_mb:.2f} MB, {network.dtype}{extra}")
        path = network_path(context.scene)
        if path is None or not path.is_file():
            col.alert = True
            col.label(text="The bundle file is missing", icon='ERROR')


def _wrapped(layout, text: str, width: int = 48, icon='NONE') -> None:
    for i, line in enumerate(textwrap.wrap(text, width) or [""]):
        layout.label(text=line, icon=icon if i == 0 else 'BLANK1')


def _draw_running(layout, props) -> None:
    """The running session: progress bar, epoch, losses, time left, Cancel."""
    text = f"{100 * props.fraction:.0f} %  step {props.step}/{props.total_steps}" if props.total_steps \
        else props.status
    if hasattr(layout, "progress"):  # Blender 4.0+
        layout.progress(factor=props.fraction, type='BAR', text=text)
    else:
        layout.label(text=text)
    col = layout.column(align=True)
    if props.epochs:
        col.label(text=f"Epoch {props.epoch}/{props.epochs} ({props.phase})")
    if props.loss >= 0:
        col.label(text=f"Loss {props.loss:.4f}")
    if props.val_loss >= 0:
        col.label(text=f"Validation loss {props.val_loss:.4f}")
    col.label(text=f"Time left {train_ops.duration(props.eta_s)}" if props.eta_s >= 0 else "Time left: estimating")
    col.label(text=props.status)
    layout.operator(train_ops.COURTSIDE_OT_cancel_training.bl_idname, text="Cancel (Esc)", icon='CANCEL')


class COURTSIDE_PT_network_training(SidebarPanel, bpy.types.Panel):
    bl_idname = "COURTSIDE_PT_network_training"
    bl_label = "Training"
    bl_parent_id = "COURTSIDE_PT_network"

    def draw(self, context):
        layout = self.layout
        props = context.window_manager.courtside_training
        if train_ops.active_session() is not None:
            _draw_running(layout, props)
            return
        settings = context.scene.courtside.training
        col = layout.column(align=True)
        col.use_property_split = True
        col.use_property_decorate = False
        for name in ("preset", "epochs", "control_epochs", "experts", "hidden", "seed", "device", "threads",
                     "balance_share", "float16", "run_folder"):
            col.prop(settings, name)
        paths, skipped = train_ops.library_clips(context.scene)
        info = layout.column(align=True)
        info.enabled = False
        info.label(text=f"{len(paths)} BVH clip(s) in the library" + (f", {len(skipped)} skipped" if skipped else ""))
        if paths:
            seconds, rows = train_ops.estimate(context.scene)
            info.label(text=f"Estimated time: {describe_estimate(seconds)} ({rows} frames, CPU)", icon='TIME')
        folder = train_ops.run_folder(context, create=False)
        info.label(text=f"Run: {folder.name}", icon='FILE_FOLDER')
        checkpoint = checkpoint_info(folder)
        op = train_ops.COURTSIDE_OT_train_network.bl_idname
        if checkpoint:
            row = layout.row(align=True)
            done, total = checkpoint["epochs_done"], checkpoint["epochs"]
            text = f"Resume (epoch {done}/{total})" if done is not None and total else "Resume"
            row.operator(op, text=text, icon='PLAY').resume = True
            row.operator(op, text="Start Over", icon='FILE_REFRESH').start_over = True
        else:
            layout.operator(op, text="Train Network", icon='PLAY')
        if props.state == FAILED and props.error:
            box = layout.box()
            box.alert = True
            _wrapped(box, props.error, icon='ERROR')
        elif props.state == CANCELLED:
            layout.label(text=f"Cancelled: {props.status}", icon='CANCEL')
        elif props.state == FINISHED:
            layout.label(text=f"Finished in {train_ops.duration(props.seconds)}", icon='CHECKMARK')


classes = (COURTSIDE_PT_network, COURTSIDE_PT_network_training)
