"""Action labels in Blender: the segment list, the label edits, timeline markers, number keys, Table 1.

The edits are core's (`core.labels.set_label` ...); this module maps Blender frames to clip frames
(Blender frame = clip frame + 1), stores the result on the library entry, marks the labels as the
user's (so re-analysis keeps them), writes the sidecar and redraws the markers.
"""
from __future__ import annotations

import bpy

from ..core.errors import CourtsideError
from ..core.labels import (LABELS, clear_label, delete_segment, format_statistics, label_statistics,
                           merge_segments, set_label, split_segment, values_from_segments)
from . import clip_store
from .panels import SidebarPanel

MARKER_PREFIX = "\u25b8"  # "▸": only markers named with it are Courtside's
LABEL_ITEMS = [(label, label.capitalize(), f"Label frames {label}", i + 1) for i, label in enumerate(LABELS)]
NUMBER_KEYS = ("ONE", "TWO", "THREE", "FOUR", "FIVE")  # stand, move, dribble, hold, shoot
KEYMAP = ("Dopesheet", 'DOPESHEET_EDITOR')  # the Dope Sheet editor, the Timeline included

_keymap_items: list = []


# -- Markers -------------------------------------------------------------------------------------------

def refresh_markers(scene) -> None:
    """One marker "▸label" at each segment's first frame of the active clip; other markers untouched."""
    markers = scene.timeline_markers
    for marker in [m for m in markers if m.name.startswith(MARKER_PREFIX)]:
        markers.remove(marker)
    library = getattr(scene, "courtside", None)
    if library is None or not 0 <= library.active_clip_index < len(library.clips):
        return
    for segment in library.clips[library.active_clip_index].segments:
        markers.new(f"{MARKER_PREFIX}{segment.label}", frame=segment.start + 1)


# -- Statistics (the paper's Table 1) ----------------------------------------------------------------------

def labelled_entries(scene) -> list:
    return [e for e in scene.courtside.clips if (e.analyzed or e.labels_edited) and e.frames > 0 and e.fps > 0]


def library_statistics(scene) -> list[dict]:
    """Table 1 rows (label, minutes, share) over the library's analysed or labelled clips."""
    per_clip = [(values_from_segments(clip_store.segments_of(e), e.frames), e.fps) for e in labelled_entries(scene)]
    return label_statistics(per_clip)


def library_statistics_text(scene=None) -> str:
    """Table 1 as text, for scripts: `addon.blender.labels_ui.library_statistics_text()`."""
    scene = scene or bpy.context.scene
    count, total = len(labelled_entries(scene)), len(scene.courtside.clips)
    return f"{format_statistics(library_statistics(scene))}\n({count} of {total} clips labelled)"


# -- The edits ---------------------------------------------------------------------------------------------

def frame_range(context, start: int, end: int) -> tuple[int, int]:
    """Blender frames: start..end when given (> 0), else the preview range when on, else the current frame."""
    scene = context.scene
    if start > 0:
        return start, max(start, end)
    if scene.use_preview_range:
        return scene.frame_preview_start, scene.frame_preview_end
    return scene.frame_current, scene.frame_current


def clip_range(entry, blender_range: tuple[int, int]) -> tuple[int, int]:
    """Blender frames -> clip frames, cut to the clip; an error when nothing of it is in the clip."""
    start, end = blender_range[0] - 1, blender_range[1] - 1
    if end < 0 or start >= entry.frames:
        raise CourtsideError(f"frames {blender_range[0]}-{blender_range[1]} are outside the clip "
                             f"(frames 1-{entry.frames})")
    return max(start, 0), min(end, entry.frames - 1)


class _LabelEdit(clip_store.NeedsActiveClip):
    """Shared by the label operators: poll, and apply an edit of the active clip's segments."""

    bl_options = {'REGISTER', 'UNDO'}

    def apply(self, context, edit):
        """edit(entry, segments) -> (new segments, new active index); stores, saves and reports."""
        entry = clip_store.active_entry(context)
        try:
            segments, active = edit(entry, clip_store.segments_of(entry))
        except CourtsideError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        clip_store.store_segments(entry, segments, active)
        entry.labels_edited = True
        refresh_markers(context.scene)
        try:
            warning = clip_store.save_labels(context, entry)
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
_RANGE_HELP = "First Blender frame; 0: the preview range when it is on, else the current frame"


class COURTSIDE_OT_label_set(_LabelEdit, bpy.types.Operator):
    """Give the frames a label: the preview range when it is on, else the current frame"""

    bl_idname = "courtside.label_set"
    bl_label = "Set Label"

    label: bpy.props.EnumProperty(name="Label", items=LABEL_ITEMS)
    start: bpy.props.IntProperty(name="Start", default=0, min=0, description=_RANGE_HELP, options={'SKIP_SAVE'})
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
    start: bpy.props.IntProperty(name="Start", default=0, min=0, description=_RANGE_HELP, options={'SKIP_SAVE'})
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


# -- Sidebar ---------------------------------------------------------------------------------------------

class COURTSIDE_UL_segments(bpy.types.UIList):
    """Label segments; frames shown as Blender frames (clip frame + 1)."""

    bl_idname = "COURTSIDE_UL_segments"

    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.label(text=item.label.capitalize(), icon='BOOKMARKS')
        row.label(text=f"{item.start + 1}")
        row.label(text=f"{item.end + 1}")


class COURTSIDE_PT_analysis(clip_store.NeedsActiveClip, SidebarPanel, bpy.types.Panel):
    bl_idname = "COURTSIDE_PT_analysis"
    bl_label = "Analysis"

    def draw(self, context):
        layout = self.layout
        entry = clip_store.active_entry(context)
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


class COURTSIDE_PT_labels(clip_store.NeedsActiveClip, SidebarPanel, bpy.types.Panel):
    bl_idname = "COURTSIDE_PT_labels"
    bl_label = "Labels"

    def draw(self, context):
        layout = self.layout
        entry = clip_store.active_entry(context)
        header = layout.row()
        header.label(text="Start / end in Blender frames")
        header.label(text="Edited" if entry.labels_edited else "Automatic",
                     icon='GREASEPENCIL' if entry.labels_edited else 'AUTO')
        row = layout.row()
        row.template_list(COURTSIDE_UL_segments.bl_idname, "", entry, "segments", entry, "active_segment_index",
                          rows=5)
        side = row.column(align=True)
        side.operator(COURTSIDE_OT_label_split.bl_idname, text="", icon='SNAP_MIDPOINT')
        side.operator(COURTSIDE_OT_label_merge.bl_idname, text="", icon='AUTOMERGE_ON')
        side.operator(COURTSIDE_OT_label_delete.bl_idname, text="", icon='X')
        scene = context.scene
        where = (f"frames {scene.frame_preview_start}-{scene.frame_preview_end}" if scene.use_preview_range
                 else f"frame {scene.frame_current}")
        layout.label(text=f"Set on {where} (keys 1-5 in the Timeline):")
        buttons = layout.row(align=True)
        for label, text, _, number in LABEL_ITEMS:
            buttons.operator(COURTSIDE_OT_label_set.bl_idname, text=f"{number} {text}").label = label
        layout.operator(COURTSIDE_OT_label_clear.bl_idname, icon='TRASH').label = 'ALL'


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
        for row in library_statistics(context.scene):
            grid.label(text=row["label"].capitalize())
            grid.label(text=f"{row['minutes']:.2f}")
            grid.label(text=f"{100 * row['share']:.1f} %")
        count = len(labelled_entries(context.scene))
        layout.label(text=f"{count} of {len(context.scene.courtside.clips)} clips labelled")


classes = (COURTSIDE_OT_label_set, COURTSIDE_OT_label_clear, COURTSIDE_OT_label_split, COURTSIDE_OT_label_merge,
           COURTSIDE_OT_label_delete, COURTSIDE_UL_segments, COURTSIDE_PT_analysis, COURTSIDE_PT_labels,
           COURTSIDE_PT_library_statistics)


# -- Keys 1-5 ------------------------------------------------------------------------------------------------

def register_keymaps() -> None:
    """Number keys 1-5 set stand / move / dribble / hold / shoot in the Dope Sheet and Timeline.

    The add-on key configuration does not exist in background mode (`blender -b`): no keys then.
    """
    keyconfig = bpy.context.window_manager.keyconfigs.addon
    if keyconfig is None:
        return
    keymap = keyconfig.keymaps.new(name=KEYMAP[0], space_type=KEYMAP[1])
    for key, label in zip(NUMBER_KEYS, LABELS):
        item = keymap.keymap_items.new(COURTSIDE_OT_label_set.bl_idname, key, 'PRESS')
        item.properties.label = label
        _keymap_items.append((keymap, item))


def unregister_keymaps() -> None:
    for keymap, item in _keymap_items:
        try:
            keymap.keymap_items.remove(item)
        except (ReferenceError, RuntimeError):  # the key configuration went first (Blender quitting)
            pass
    _keymap_items.clear()
