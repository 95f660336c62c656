"""Contact overrides: `courtside.contact_override` / `contact_override_clear` force one contact bone on or
off over a frame range, `courtside.contact_settings_reset` resets the library's thresholds.

The override operators map Blender frames to clip frames like the label edits (preview range, else
the current frame), keep the overrides on the library entry and in the sidecar (`contacts.overrides`,
clip frames), and analyse the clip again so its contact curves, labels and phases follow at once. The
analysis runs before anything is stored: when it fails, nothing changes.
"""
from __future__ import annotations

import bpy

from ..data import ball, library
from ..data.library import BONE_ITEMS
from ..jobs.analysis import analyse_entry
from .label_ops import RANGE_HELP
from .reporting import reports_errors


class _OverrideEdit(library.NeedsActiveClip):
    """Shared by the override operators: compute the new overrides, re-analyse the clip with them, store."""

    bl_options = {'REGISTER', 'UNDO'}

    start: bpy.props.IntProperty(name="Start", default=0, min=0, description=RANGE_HELP, options={'SKIP_SAVE'})
    end: bpy.props.IntProperty(name="End", default=0, min=0, description="Last Blender frame (with Start)",
                               options={'SKIP_SAVE'})

    @reports_errors
    def apply(self, context, edit):
        """edit(entry, overrides, (start, end) clip frames) -> new overrides, or None when nothing changes."""
        entry = library.active_entry(context)
        clip_frames = library.clip_range(entry, library.frame_range(context, self.start, self.end))
        old = library.overrides_of(entry)
        new = edit(entry, old, clip_frames)
        if new is None:
            self.report({'INFO'}, "no contact override there; nothing changed")
            return {'CANCELLED'}
        # Stage 1 of the analysis runs before anything is stored: its errors leave all as it was.
        result = analyse_entry(context, entry, use_ball_object=True, overrides=new)
        entry.contact_overrides_edited = True  # the entry's list wins, even when the sidecar could not be written
        library.refresh_markers(context.scene)
        ball.show_only_active_ball(context.scene)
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
            return library.set_override(overrides, entry.frames, self.bone, *frames, self.value)

        return self.apply(context, edit)


class COURTSIDE_OT_contact_override_clear(_OverrideEdit, bpy.types.Operator):
    """Remove the contact overrides of a bone (or all bones) from the frames: the preview range when it is on,
    else the current frame"""

    bl_idname = "courtside.contact_override_clear"
    bl_label = "Clear Contact Overrides"

    bone: bpy.props.EnumProperty(name="Bone", items=[('ALL', "All", "Every contact bone")] + BONE_ITEMS)

    def execute(self, context):
        def edit(entry, overrides, frames):
            new = library.clear_overrides(overrides, entry.frames, None if self.bone == 'ALL' else self.bone, *frames)
            return None if new == library.overrides_from_masks(library.override_masks(overrides, entry.frames)) else new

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


classes = (COURTSIDE_OT_contact_override, COURTSIDE_OT_contact_override_clear, COURTSIDE_OT_contact_settings_reset)
