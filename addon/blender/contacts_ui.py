"""Contacts in Blender: the library's contact thresholds, and the user's contact overrides.

- The thresholds (`scene.courtside.contact_settings`) mirror core's `ContactSettings`; every clip
  the library analyses uses them, and its sidecar records them (`contacts.settings`).
- An override forces one contact bone on or off over a frame range. The operators map Blender
  frames to clip frames like the label edits (preview range, else the current frame), keep the
  overrides on the library entry and in the sidecar (`contacts.overrides`, clip frames), and
  analyse the clip again so its contact curves, labels and phases follow at once. The analysis
  runs before anything is stored: when it fails, nothing changes.
"""
from __future__ import annotations

from dataclasses import fields

import bpy
import numpy as np

from ..core.ball import BALL_RADIUS_M
from ..core.contacts import CONTACT_BONES, ContactSettings, intervals
from ..core.errors import CourtsideError
from . import analysis_ops, ball_object, clip_store, labels_ui
from .panels import SidebarPanel

BONE_ITEMS = [(bone, bone.replace("_", " ").title(), f"The {bone.replace('_', ' ')} contact", i)
              for i, bone in enumerate(CONTACT_BONES)]
_DEFAULTS = ContactSettings()
FIXED_FIELDS = ("ball_radius",)  # the ball object is a 0.12 m sphere: not a threshold to tune


# -- Properties ------------------------------------------------------------------------------------------

class COURTSIDE_PG_contact_override(bpy.types.PropertyGroup):
    """One contact override: the bone's contact forced on or off over clip frames start..end (inclusive)."""

    bone: bpy.props.EnumProperty(name="Bone", items=BONE_ITEMS)
    start: bpy.props.IntProperty(name="Start", min=0)
    end: bpy.props.IntProperty(name="End", min=0)
    value: bpy.props.BoolProperty(name="On", description="Forced in contact (on) or not (off)")


def _fixed_ball_radius(self) -> float:
    return BALL_RADIUS_M


class COURTSIDE_PG_contact_settings(bpy.types.PropertyGroup):
    """The library's contact thresholds: every field of core.contacts.ContactSettings, its defaults."""

    foot_height: bpy.props.FloatProperty(
        name="Foot Height", default=_DEFAULTS.foot_height, min=0.0, soft_max=0.5, step=0.5, precision=3,
        unit='LENGTH', description="A foot is in contact when its end is at most this high above the floor (m)")
    foot_speed: bpy.props.FloatProperty(
        name="Foot Speed", default=_DEFAULTS.foot_speed, min=0.0, soft_max=5.0, step=10, precision=2,
        unit='VELOCITY', description="... and slower than this (m/s)")
    hand_offset: bpy.props.FloatProperty(
        name="Hand Offset", default=_DEFAULTS.hand_offset, min=0.0, soft_max=0.3, step=0.5, precision=3,
        unit='LENGTH', description="The palm centre, this far along the hand bone towards the fingers (m)")
    hand_margin: bpy.props.FloatProperty(
        name="Hand Margin", default=_DEFAULTS.hand_margin, min=0.0, soft_max=0.3, step=0.5, precision=3,
        unit='LENGTH', description="A hand is in contact when the ball's surface is at most this far from "
                                   "the palm centre (m)")
    ball_radius: bpy.props.FloatProperty(
        name="Ball Radius", get=_fixed_ball_radius, precision=3, unit='LENGTH',
        description="The ball's radius (m), fixed: the ball object is a 0.12 m sphere")
    ball_margin: bpy.props.FloatProperty(
        name="Ball Margin", default=_DEFAULTS.ball_margin, min=0.0, soft_max=0.3, step=0.5, precision=3,
        unit='LENGTH', description="The ball touches the floor when its surface is at most this high (m)")
    foot_gap_s: bpy.props.FloatProperty(
        name="Foot Gap", default=_DEFAULTS.foot_gap_s, min=0.0, soft_max=1.0, step=1, precision=3,
        unit='TIME_ABSOLUTE', description="A foot lifting for less than this stays in contact (marker noise, s)")
    foot_min_s: bpy.props.FloatProperty(
        name="Foot Min", default=_DEFAULTS.foot_min_s, min=0.0, soft_max=1.0, step=1, precision=3,
        unit='TIME_ABSOLUTE', description="A foot touch shorter than this is not a contact (s)")

    def to_core(self) -> ContactSettings:
        """The core settings; values rounded to 6 digits (Blender keeps 32-bit floats: 0.075 stays 0.075)."""
        return ContactSettings(**{f.name: float(f"{getattr(self, f.name):.6g}") for f in fields(ContactSettings)})

    def reset(self) -> None:
        for f in fields(ContactSettings):
            if f.name not in FIXED_FIELDS:
                setattr(self, f.name, getattr(_DEFAULTS, f.name))


property_classes = (COURTSIDE_PG_contact_override, COURTSIDE_PG_contact_settings)


# -- Override edits (clip frames; pure, on sidecar records) -----------------------------------------------

def override_masks(overrides: list[dict], frames: int) -> np.ndarray:
    """(5, F) int8 per bone: 1 forced on, -1 forced off, 0 free; the later override wins, as in core."""
    masks = np.zeros((len(CONTACT_BONES), frames), dtype=np.int8)
    for o in overrides:
        masks[CONTACT_BONES.index(o["bone"]), max(o["start"], 0):o["end"] + 1] = 1 if o["value"] else -1
    return masks


def overrides_from_masks(masks: np.ndarray) -> list[dict]:
    """The fewest overrides for the masks: one per run, by bone then start (none overlap)."""
    out = []
    for k, bone in enumerate(CONTACT_BONES):
        for value in (1, -1):
            out += [{"bone": bone, "start": s, "end": e, "value": int(value > 0)}
                    for s, e in intervals(masks[k] == value)]
    return sorted(out, key=lambda o: (CONTACT_BONES.index(o["bone"]), o["start"]))


def set_override(overrides: list[dict], frames: int, bone: str, start: int, end: int, value: bool) -> list[dict]:
    """Force `bone` on (or off) over clip frames start..end; touching overrides of the same value join."""
    masks = override_masks(overrides, frames)
    masks[CONTACT_BONES.index(bone), start:end + 1] = 1 if value else -1
    return overrides_from_masks(masks)


def clear_overrides(overrides: list[dict], frames: int, bone: str | None, start: int, end: int) -> list[dict]:
    """Free clip frames start..end of `bone` (None: every bone): overlapping overrides are trimmed or split."""
    masks = override_masks(overrides, frames)
    rows = slice(None) if bone is None else CONTACT_BONES.index(bone)
    masks[rows, start:end + 1] = 0
    return overrides_from_masks(masks)


def _blender_range(o) -> str:
    return f"{o.start + 1}-{o.end + 1}" if o.end > o.start else f"{o.start + 1}"


# -- Operators ---------------------------------------------------------------------------------------------

_RANGE_HELP = "First Blender frame; 0: the preview range when it is on, else the current frame"


class _OverrideEdit(clip_store.NeedsActiveClip):
    """Shared by the override operators: compute the new overrides, re-analyse the clip with them, store."""

    bl_options = {'REGISTER', 'UNDO'}

    start: bpy.props.IntProperty(name="Start", default=0, min=0, description=_RANGE_HELP, options={'SKIP_SAVE'})
    end: bpy.props.IntProperty(name="End", default=0, min=0, description="Last Blender frame (with Start)",
                               options={'SKIP_SAVE'})

    def apply(self, context, edit):
        """edit(entry, overrides, (start, end) clip frames) -> new overrides, or None when nothing changes."""
        entry = clip_store.active_entry(context)
        try:
            clip_frames = labels_ui.clip_range(entry, labels_ui.frame_range(context, self.start, self.end))
            old = clip_store.overrides_of(entry)
            new = edit(entry, old, clip_frames)
            if new is None:
                self.report({'INFO'}, "no contact override there; nothing changed")
                return {'CANCELLED'}
            # Stage 1 of the analysis runs before anything is stored: its errors leave all as it was.
            result = analysis_ops.analyse_entry(context, entry, use_ball_object=True, overrides=new)
        except CourtsideError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        entry.contact_overrides_edited = True  # the entry's list wins, even when the sidecar could not be written
        labels_ui.refresh_markers(context.scene)
        ball_object.show_only_active_ball(context.scene)
        for info in result.infos:
            self.report({'INFO'}, info)
        for warning in result.warnings:
            self.report({'WARNING'}, warning)
        return {'FINISHED'}


class COURTSIDE_OT_contact_override(_OverrideEdit, bpy.types.Operator):
    """Force a bone's contact on or off over the frames: the preview range when it is on, else the current frame"""

    bl_idname = "courtside.contact_override"
    bl_label = "Force Contact"

    bone: bpy.props.EnumProperty(name="Bone", items=BONE_ITEMS)
    value: bpy.props.BoolProperty(name="On", default=True, description="In contact (on) or not (off)",
                                  options={'SKIP_SAVE'})

    def execute(self, context):
        def edit(entry, overrides, frames):
            return set_override(overrides, entry.frames, self.bone, *frames, self.value)

        return self.apply(context, edit)


class COURTSIDE_OT_contact_override_clear(_OverrideEdit, bpy.types.Operator):
    """Remove the contact overrides of a bone (or all bones) from the frames: the preview range when it is on,
    else the current frame"""

    bl_idname = "courtside.contact_override_clear"
    bl_label = "Clear Contact Overrides"

    bone: bpy.props.EnumProperty(name="Bone", items=[('ALL', "All", "Every contact bone")] + BONE_ITEMS)

    def execute(self, context):
        def edit(entry, overrides, frames):
            new = clear_overrides(overrides, entry.frames, None if self.bone == 'ALL' else self.bone, *frames)
            return None if new == overrides_from_masks(override_masks(overrides, entry.frames)) else new

        return self.apply(context, edit)


class COURTSIDE_OT_contact_settings_reset(bpy.types.Operator):
    """Set the library's contact thresholds back to their defaults (they apply at the next analysis)"""

    bl_idname = "courtside.contact_settings_reset"
    bl_label = "Reset to Defaults"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return getattr(context.scene, "courtside", None) is not None

    def execute(self, context):
        context.scene.courtside.contact_settings.reset()
        return {'FINISHED'}


# -- Sidebar -------------------------------------------------------------------------------------------------

class COURTSIDE_UL_contact_overrides(bpy.types.UIList):
    """Contact overrides; frames shown as Blender frames (clip frame + 1)."""

    bl_idname = "COURTSIDE_UL_contact_overrides"

    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.label(text=item.bone.replace("_", " ").title(), icon='CHECKBOX_HLT' if item.value else 'CHECKBOX_DEHLT')
        row.label(text="On" if item.value else "Off")
        row.label(text=_blender_range(item))


class COURTSIDE_PT_contacts(clip_store.NeedsActiveClip, SidebarPanel, bpy.types.Panel):
    bl_idname = "COURTSIDE_PT_contacts"
    bl_label = "Contacts"
    bl_parent_id = labels_ui.COURTSIDE_PT_analysis.bl_idname

    def draw(self, context):
        layout = self.layout
        entry = clip_store.active_entry(context)
        library = context.scene.courtside
        layout.label(text="Overrides (Blender frames)")
        row = layout.row()
        row.template_list(COURTSIDE_UL_contact_overrides.bl_idname, "", entry, "contact_overrides", entry,
                          "active_override_index", rows=3)
        if 0 <= entry.active_override_index < len(entry.contact_overrides):  # remove the selected one
            selected = entry.contact_overrides[entry.active_override_index]
            remove = row.column(align=True).operator(COURTSIDE_OT_contact_override_clear.bl_idname, text="",
                                                     icon='X')
            remove.bone, remove.start, remove.end = selected.bone, selected.start + 1, selected.end + 1
        scene = context.scene
        where = (f"frames {scene.frame_preview_start}-{scene.frame_preview_end}" if scene.use_preview_range
                 else f"frame {scene.frame_current}")
        layout.prop(library, "contact_bone", text="Bone")
        layout.label(text=f"On {where}:")
        buttons = layout.row(align=True)
        for value, text in ((True, "Force On"), (False, "Force Off")):
            op = buttons.operator(COURTSIDE_OT_contact_override.bl_idname, text=text)
            op.bone, op.value = library.contact_bone, value
        clear = layout.row(align=True)
        clear.operator(COURTSIDE_OT_contact_override_clear.bl_idname, text="Clear", icon='TRASH').bone = \
            library.contact_bone
        clear.operator(COURTSIDE_OT_contact_override_clear.bl_idname, text="Clear All Bones").bone = 'ALL'


class COURTSIDE_PT_contact_thresholds(SidebarPanel, bpy.types.Panel):
    bl_idname = "COURTSIDE_PT_contact_thresholds"
    bl_label = "Contact Thresholds"
    bl_parent_id = labels_ui.COURTSIDE_PT_analysis.bl_idname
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
            line.enabled = f.name not in FIXED_FIELDS
            line.prop(settings, f.name)
        layout.operator(COURTSIDE_OT_contact_settings_reset.bl_idname, icon='LOOP_BACK')
        note = layout.column(align=True)
        note.enabled = False
        note.label(text="For every clip of the library,")
        note.label(text="at its next analysis")


classes = (COURTSIDE_OT_contact_override, COURTSIDE_OT_contact_override_clear, COURTSIDE_OT_contact_settings_reset,
           COURTSIDE_UL_contact_overrides, COURTSIDE_PT_contacts, COURTSIDE_PT_contact_thresholds)
