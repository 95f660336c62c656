"""The "Courtside" tab of the 3D View sidebar: the panel mixin, the Clip Library panel and its list, the
File > Import menu entry."""
from __future__ import annotations

import bpy

from ..ops.import_ops import COURTSIDE_OT_import_clips


class SidebarPanel:
    """Mixin of every panel in the 3D View sidebar's "Courtside" tab (shown once the add-on's
    scene properties exist)."""

    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Courtside"

    @classmethod
    def poll(cls, context):
        return getattr(context.scene, "courtside", None) is not None


class COURTSIDE_UL_clips(bpy.types.UIList):
    bl_idname = "COURTSIDE_UL_clips"

    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        if self.layout_type in {'DEFAULT', 'COMPACT'}:
            row = layout.row(align=True)
            row.label(text=item.name, icon='ACTION')
            row.label(text=f"{item.fps:g} fps")
            row.label(text=f"{item.frames} f")
            row.label(text=f"{item.duration:.2f} s")
            row.label(text=item.ball_source)
        else:  # GRID
            layout.alignment = 'CENTER'
            layout.label(text=item.name, icon='ACTION')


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


def menu_import(self, context):
    self.layout.operator(COURTSIDE_OT_import_clips.bl_idname, text="Courtside Clips (.bvh, .fbx)")


classes = (COURTSIDE_UL_clips, COURTSIDE_PT_clip_library)
