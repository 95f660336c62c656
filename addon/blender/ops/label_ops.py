"""Action-label edits: `courtside.label_set/clear/split/merge/delete`.

The edits are core's (`core.labels.set_label` ...); the operators map Blender frames to clip frames
(`data.library.clip_range`), store the result on the library entry, mark the labels as the user's (so
re-analysis keeps them), write the sidecar and redraw the markers.
"""
from __future__ import annotations

import bpy

from ...core.errors import CourtsideError
from ...core.labels import clear_label, delete_segment, merge_segments, set_label, split_segment
from ..data import library
from ..data.library import LABEL_ITEMS, clip_range, frame_range
from .reporting import reports_errors


class _LabelEdit(library.NeedsActiveClip):
    """Shared by the label operators: poll, and apply an edit of the active clip's segments."""

    bl_options = {'REGISTER', 'UNDO'}

    @reports_errors
    def apply(self, context, edit):
        """edit(entry, segments) -> (new segments, new active index); stores, saves and reports."""
        entry = library.active_entry(context)
        segments, active = edit(entry, library.segments_of(entry))
        library.store_segments(entry, segments, active)
        entry.labels_edited = True
        library.refresh_markers(context.scene)
        try:
            warning = library.save_labels(context, entry)
        except CourtsideError as error:  # a damaged sidecar: the labels stay, the file is not replaced
            warning = f"sidecar not written: {error}"
        if warning:
            self.report({'WARNING'}, warning)
        return {'FINISHED'}


def _active_segment(entry, segments) -> int:
    index = entry.active_segment_index
    if not 0 <= index < len(segments):
        raise CourtsideError("no segment selected")
    return index


def _index_of(segments, label: str, frame: int) -> int:
    return next((i for i, s in enumerate(segments) if s.label == label and s.start <= frame <= s.end), 0)


# SKIP_SAVE: frames given once (a script, the redo panel) must not stick to the next key press.
RANGE_HELP = "First Blender frame; 0: the preview range when it is on, else the current frame"


class COURTSIDE_OT_label_set(_LabelEdit, bpy.types.Operator):
    """Give the frames a label: the preview range when it is on, else the current frame"""

    bl_idname = "courtside.label_set"
    bl_label = "Set Label"

    label: bpy.props.EnumProperty(name="Label", items=LABEL_ITEMS)
    start: bpy.props.IntProperty(name="Start", default=0, min=0, description=RANGE_HELP, options={'SKIP_SAVE'})
    end: bpy.props.IntProperty(name="End", default=0, min=0, description="Last Blender frame (with Start)",
                               options={'SKIP_SAVE'})

    def execute(self, context):
        def edit(entry, segments):
            start, end = clip_range(entry, frame_range(context, self.start, self.end))
            new = set_label(segments, self.label, start, end)
            return new, _index_of(new, self.label, start)

        return self.apply(context, edit)


class COURTSIDE_OT_label_clear(_LabelEdit, bpy.types.Operator):
    """Remove a label (or all labels) from the frames: the preview range when it is on, else the current frame"""

    bl_idname = "courtside.label_clear"
    bl_label = "Clear Label"

    label: bpy.props.EnumProperty(name="Label", items=[('ALL', "All", "Every label")] + LABEL_ITEMS)
    start: bpy.props.IntProperty(name="Start", default=0, min=0, description=RANGE_HELP, options={'SKIP_SAVE'})
    end: bpy.props.IntProperty(name="End", default=0, min=0, description="Last Blender frame (with Start)",
                               options={'SKIP_SAVE'})

    def execute(self, context):
        def edit(entry, segments):
            start, end = clip_range(entry, frame_range(context, self.start, self.end))
            return clear_label(segments, None if self.label == 'ALL' else self.label, start, end), None

        return self.apply(context, edit)


class COURTSIDE_OT_label_split(_LabelEdit, bpy.types.Operator):
    """Split the selected segment at the current frame (it starts the second part)"""

    bl_idname = "courtside.label_split"
    bl_label = "Split Segment"

    def execute(self, context):
        def edit(entry, segments):
            index = _active_segment(entry, segments)
            return split_segment(segments, index, context.scene.frame_current - 1), index

        return self.apply(context, edit)


class COURTSIDE_OT_label_merge(_LabelEdit, bpy.types.Operator):
    """Merge the selected segment with the next one in the list (the merged one keeps the first's label)"""

    bl_idname = "courtside.label_merge"
    bl_label = "Merge with Next"

    def execute(self, context):
        def edit(entry, segments):
            index = _active_segment(entry, segments)
            if index + 1 >= len(segments):
                raise CourtsideError("the selected segment is the last one; nothing to merge it with")
            merged = merge_segments(segments, index, index + 1)
            first = segments[index]
            return merged, _index_of(merged, first.label, first.start)

        return self.apply(context, edit)


class COURTSIDE_OT_label_delete(_LabelEdit, bpy.types.Operator):
    """Delete the selected segment"""

    bl_idname = "courtside.label_delete"
    bl_label = "Delete Segment"

    def execute(self, context):
        def edit(entry, segments):
            index = _active_segment(entry, segments)
            return delete_segment(segments, index), min(index, len(segments) - 2)

        return self.apply(context, edit)


classes = (COURTSIDE_OT_label_set, COURTSIDE_OT_label_clear, COURTSIDE_OT_label_split, COURTSIDE_OT_label_merge,
           COURTSIDE_OT_label_delete)
