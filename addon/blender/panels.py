"""The "Courtside" tab of the 3D View sidebar."""
from __future__ import annotations

import bpy

from .ops_import import COURTSIDE_OT_import_clips
from .ui_list import COURTSIDE_UL_clips


class SidebarPanel:
    """Mixin of every panel in the 3D View sidebar's "Courtside" tab (shown once the add-on's
    scene properties exist)."""

    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Courtside"

    @classmethod
    def poll(cls, context):
        return getattr(context.scene, "courtside", None) is not None


class COURTSIDE_PT_clip_library(SidebarPanel, bpy.types.Panel):
    bl_idname = "COURTSIDE_PT_clip_library"
    bl_label = "Clip Library"

    def draw(self, context):
        layout = self.layout
        library = context.scene.courtside
        layout.operator(COURTSIDE_OT_import_clips.bl_idname, icon='IMPORT')
        layout.template_list(COURTSIDE_UL_clips.bl_idname, "", library, "clips", library, "active_clip_index",
                             rows=4)
        if not 0 <= library.active_clip_index < len(library.clips):
            return
        clip = library.clips[library.active_clip_index]
        col = layout.column(align=True)
        col.use_property_split = True
        col.use_property_decorate = False
        col.prop(clip, "armature")
        col.prop(clip, "action")
        col.prop(clip, "ball_source")
        col.prop(clip, "roles_json", text="Roles")
        info = layout.column(align=True)
        info.enabled = False
        info.label(text=clip.filepath or "(no file)", icon='FILE')
        tpose = "none" if clip.tpose_frame < 0 else f"frame {clip.tpose_frame} removed"
        info.label(text=f"{clip.joints} joints, {clip.height_m:.2f} m, unit {clip.unit_name}, T-pose {tpose}")


classes = (COURTSIDE_PT_clip_library,)
