"""The Retarget panel: the source armature, the bone map as a list (auto map, per-row override, presets)
and the Retarget Take button, for the active (target) armature."""
from __future__ import annotations

import bpy

from ..ops import retarget_ops
from ..ops.bake_ops import active_armature
from .panels import SidebarPanel


class COURTSIDE_UL_bone_map(bpy.types.UIList):
    """One row per body chain: the chain, and its bones (editable: the per-row override)."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        split = row.split(factor=0.4)
        split.label(text=item.chain.replace("_", " "), icon='BONE_DATA' if item.bones else 'ERROR')
        split.prop(item, "bones", text="", emboss=True)


class COURTSIDE_PT_retarget(SidebarPanel, bpy.types.Panel):
    bl_idname = "COURTSIDE_PT_retarget"
    bl_label = "Retarget"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        obj = active_armature(context)
        if obj is None:
            layout.label(text="Make the target armature active", icon='ARMATURE_DATA')
            return
        settings = obj.courtside_retarget
        layout.label(text=f"Onto: {obj.name}", icon='ARMATURE_DATA')
        if retarget_ops.is_rigify_rig(obj):
            layout.label(text="Rigify rig: keys its FK controls, limbs in FK", icon='INFO')
        layout.prop(settings, "source")
        row = layout.row(align=True)
        row.operator(retarget_ops.COURTSIDE_OT_retarget_auto_map.bl_idname, icon='AUTO')
        row.operator(retarget_ops.COURTSIDE_OT_retarget_load_map.bl_idname, text="", icon='FILEBROWSER')
        row.operator(retarget_ops.COURTSIDE_OT_retarget_save_map.bl_idname, text="", icon='FILE_TICK')
        layout.template_list("COURTSIDE_UL_bone_map", "", settings, "rows", settings, "active_row", rows=6)
        layout.prop(settings, "map_name")
        layout.prop(settings, "use_ik")
        layout.operator(retarget_ops.COURTSIDE_OT_retarget_take.bl_idname, icon='ARMATURE_DATA')


classes = (COURTSIDE_UL_bone_map, COURTSIDE_PT_retarget)
