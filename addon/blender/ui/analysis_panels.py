"""The Analysis panel and its children: the clip's analysis, its label segments (keys 1-5 set labels,
ui.keymaps), contact overrides and the library's contact thresholds; the library's label statistics."""
from __future__ import annotations

from dataclasses import fields

import bpy

from ...core.contacts import ContactSettings
from ..data import library
from ..data.library import LABEL_ITEMS
from ..ops import contact_ops, label_ops
from .panels import SidebarPanel
from .props import FIXED_CONTACT_FIELDS


def _blender_range(o) -> str:
    return f"{o.start + 1}-{o.end + 1}" if o.end > o.start else f"{o.start + 1}"


class COURTSIDE_UL_segments(bpy.types.UIList):
    """Label segments; frames shown as Blender frames (clip frame + 1)."""

    bl_idname = "COURTSIDE_UL_segments"

    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.label(text=item.label.capitalize(), icon='BOOKMARKS')
        row.label(text=f"{item.start + 1}")
        row.label(text=f"{item.end + 1}")


class COURTSIDE_PT_analysis(library.NeedsActiveClip, SidebarPanel, bpy.types.Panel):
    bl_idname = "COURTSIDE_PT_analysis"
    bl_label = "Analysis"

    def draw(self, context):
        layout = self.layout
        entry = library.active_entry(context)
        row = layout.row(align=True)
        row.operator("courtside.analyze_clip", text="Analyse Clip", icon='PLAY').all_clips = False
        row.operator("courtside.analyze_clip", text="All Clips").all_clips = True
        col = layout.column(align=True)
        col.use_property_split = True
        col.use_property_decorate = False
        col.prop(entry, "ball_object")
        if entry.ball_object is not None:  # after editing the ball: back to the solved one
            again = layout.operator("courtside.analyze_clip", text="Solve Ball Again", icon='FILE_REFRESH')
            again.use_ball_object = False
        info = layout.column(align=True)
        info.enabled = False
        info.label(text="Analysed" if entry.analyzed else "Not analysed yet")
        info.label(text=f"Ball: {entry.ball_source}")


class COURTSIDE_PT_labels(library.NeedsActiveClip, SidebarPanel, bpy.types.Panel):
    bl_idname = "COURTSIDE_PT_labels"
    bl_label = "Labels"

    def draw(self, context):
        layout = self.layout
        entry = library.active_entry(context)
        header = layout.row()
        header.label(text="Start / end in Blender frames")
        header.label(text="Edited" if entry.labels_edited else "Automatic",
                     icon='GREASEPENCIL' if entry.labels_edited else 'AUTO')
        row = layout.row()
        row.template_list(COURTSIDE_UL_segments.bl_idname, "", entry, "segments", entry, "active_segment_index",
                          rows=5)
        side = row.column(align=True)
        side.operator(label_ops.COURTSIDE_OT_label_split.bl_idname, text="", icon='SNAP_MIDPOINT')
        side.operator(label_ops.COURTSIDE_OT_label_merge.bl_idname, text="", icon='AUTOMERGE_ON')
        side.operator(label_ops.COURTSIDE_OT_label_delete.bl_idname, text="", icon='X')
        scene = context.scene
        where = (f"frames {scene.frame_preview_start}-{scene.frame_preview_end}" if scene.use_preview_range
                 else f"frame {scene.frame_current}")
        layout.label(text=f"Set on {where} (keys 1-5 in the Timeline):")
        buttons = layout.row(align=True)
        for label, text, _, number in LABEL_ITEMS:
            buttons.operator(label_ops.COURTSIDE_OT_label_set.bl_idname, text=f"{number} {text}").label = label
        layout.operator(label_ops.COURTSIDE_OT_label_clear.bl_idname, icon='TRASH').label = 'ALL'


class COURTSIDE_PT_library_statistics(SidebarPanel, bpy.types.Panel):
    bl_idname = "COURTSIDE_PT_library_statistics"
    bl_label = "Library Statistics"
    bl_options = {'DEFAULT_CLOSED'}

    @classmethod
    def poll(cls, context):
        return getattr(context.scene, "courtside", None) is not None and len(context.scene.courtside.clips) > 0

    def draw(self, context):
        layout = self.layout
        grid = layout.grid_flow(row_major=True, columns=3, even_columns=True, align=True)
        for text in ("Label", "Minutes", "Share"):
            grid.label(text=text)
        for row in library.library_statistics(context.scene):
            grid.label(text=row["label"].capitalize())
            grid.label(text=f"{row['minutes']:.2f}")
            grid.label(text=f"{100 * row['share']:.1f} %")
        count = len(library.labelled_entries(context.scene))
        layout.label(text=f"{count} of {len(context.scene.courtside.clips)} clips labelled")


class COURTSIDE_UL_contact_overrides(bpy.types.UIList):
    """Contact overrides; frames shown as Blender frames (clip frame + 1)."""

    bl_idname = "COURTSIDE_UL_contact_overrides"

    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.label(text=item.bone.replace("_", " ").title(), icon='CHECKBOX_HLT' if item.value else 'CHECKBOX_DEHLT')
        row.label(text="On" if item.value else "Off")
        row.label(text=_blender_range(item))


class COURTSIDE_PT_contacts(library.NeedsActiveClip, SidebarPanel, bpy.types.Panel):
    bl_idname = "COURTSIDE_PT_contacts"
    bl_label = "Contacts"
    bl_parent_id = COURTSIDE_PT_analysis.bl_idname

    def draw(self, context):
        layout = self.layout
        entry = library.active_entry(context)
        settings = context.scene.courtside
        layout.label(text="Overrides (Blender frames)")
        row = layout.row()
        row.template_list(COURTSIDE_UL_contact_overrides.bl_idname, "", entry, "contact_overrides", entry,
                          "active_override_index", rows=3)
        if 0 <= entry.active_override_index < len(entry.contact_overrides):  # remove the selected one
            selected = entry.contact_overrides[entry.active_override_index]
            remove = row.column(align=True).operator(contact_ops.COURTSIDE_OT_contact_override_clear.bl_idname, text="",
                                                     icon='X')
            remove.bone, remove.start, remove.end = selected.bone, selected.start + 1, selected.end + 1
        scene = context.scene
        where = (f"frames {scene.frame_preview_start}-{scene.frame_preview_end}" if scene.use_preview_range
                 else f"frame {scene.frame_current}")
        layout.prop(settings, "contact_bone", text="Bone")
        layout.label(text=f"On {where}:")
        buttons = layout.row(align=True)
        for value, text in ((True, "Force On"), (False, "Force Off")):
            op = buttons.operator(contact_ops.COURTSIDE_OT_contact_override.bl_idname, text=text)
            op.bone, op.value = settings.contact_bone, value
        clear = layout.row(align=True)
        clear.operator(contact_ops.COURTSIDE_OT_contact_override_clear.bl_idname, text="Clear", icon='TRASH').bone = \
            settings.contact_bone
        clear.operator(contact_ops.COURTSIDE_OT_contact_override_clear.bl_idname, text="Clear All Bones").bone = 'ALL'


class COURTSIDE_PT_contact_thresholds(SidebarPanel, bpy.types.Panel):
    bl_idname = "COURTSIDE_PT_contact_thresholds"
    bl_label = "Contact Thresholds"
    bl_parent_id = COURTSIDE_PT_analysis.bl_idname
    bl_options = {'DEFAULT_CLOSED'}

    @classmethod
    def poll(cls, context):
        return getattr(context.scene, "courtside", None) is not None

    def draw(self, context):
        layout = self.layout
        settings = context.scene.courtside.contact_settings
        col = layout.column(align=True)
        col.use_property_split = True
        col.use_property_decorate = False
        for f in fields(ContactSettings):
            line = col.row()
            line.enabled = f.name not in FIXED_CONTACT_FIELDS
            line.prop(settings, f.name)
        layout.operator(contact_ops.COURTSIDE_OT_contact_settings_reset.bl_idname, icon='LOOP_BACK')
        note = layout.column(align=True)
        note.enabled = False
        note.label(text="For every clip of the library,")
        note.label(text="at its next analysis")


classes = (COURTSIDE_UL_segments, COURTSIDE_PT_analysis, COURTSIDE_PT_labels, COURTSIDE_PT_library_statistics,
           COURTSIDE_UL_contact_overrides, COURTSIDE_PT_contacts, COURTSIDE_PT_contact_thresholds)
