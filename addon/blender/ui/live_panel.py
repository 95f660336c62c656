"""The "Live" panel: per-armature control source and style preset, start / stop / record, ms per step."""
from __future__ import annotations

import bpy

from ..data.network import network_status
from ..ops import live_ops, rig_ops
from .panels import SidebarPanel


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
        text, icon = network_status(context.scene)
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
        row.operator(rig_ops.COURTSIDE_OT_add_control_rig.bl_idname, icon='EMPTY_ARROWS')
        row.operator(rig_ops.COURTSIDE_OT_load_control_preset.bl_idname, text="Preset", icon='PRESET')
        layout.operator(live_ops.COURTSIDE_OT_save_style_preset.bl_idname, icon='FILE_TICK')
        status = context.window_manager.courtside_live
        row = layout.row()
        row.enabled = live_ops.active_session() is None
        row.prop(status, "shared_ball")
        row.prop(status, "root_follow", slider=True)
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


classes = (COURTSIDE_PT_live,)
