"""The clip library's data: what an entry keeps of a clip's analysis and labels, and its sidecar file.

The library entry (ui.props.COURTSIDE_PG_clip) holds the label segments and contact intervals so the
panel can show them without reading files; the sidecar next to the mocap (or in the preferences'
sidecar folder) holds the same, so they survive outside the .blend. This module converts between
the two and writes sidecars with one rule everywhere: atomically, and a read-only folder is a
warning naming the folder, never a failure. Also here: the active clip shown on its armature, the
timeline's label markers, Blender frames <-> clip frames, the contact-override edits (on sidecar
records) and the library's label statistics (the paper's Table 1).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import bpy

from ...core.contacts import CONTACT_BONES, from_intervals, intervals
from ...core.errors import CourtsideError
from ...core.labels import LABELS, Segment, format_statistics, label_statistics, parse_segments, values_from_segments
from ...core.sidecar import folder_is_writable, new_sidecar, read_sidecar, sidecar_path, write_sidecar
from . import anim, prefs

MARKER_PREFIX = "\u25b8"  # "▸": only markers named with it are Courtside's
# Enum items of the labels and contact bones (segment and override properties, their operators).
LABEL_ITEMS = [(label, label.capitalize(), f"Label frames {label}", i + 1) for i, label in enumerate(LABELS)]
BONE_ITEMS = [(bone, bone.replace("_", " ").title(), f"The {bone.replace('_', ' ')} contact", i)
              for i, bone in enumerate(CONTACT_BONES)]


def active_entry(context):
    """The active library entry, or None."""
    library = getattr(context.scene, "courtside", None)
    if library is None or not 0 <= library.active_clip_index < len(library.clips):
        return None
    return library.clips[library.active_clip_index]


class NeedsActiveClip:
    """Mixin of the panels and operators that work on the active library clip: their poll."""

    @classmethod
    def poll(cls, context):
        return active_entry(context) is not None


def show_active_clip(scene) -> None:
    """Put the active clip's Action on its armature and fit the scene's frame range and rate to it."""
    library = scene.courtside
    if not 0 <= library.active_clip_index < len(library.clips):
        return
    clip = library.clips[library.active_clip_index]
    if clip.armature is not None and clip.action is not None:
        anim.assign_action(clip.armature, clip.action)
    if clip.frames > 0:
        scene.frame_start = 1
        scene.frame_end = clip.frames
        if not 1 <= scene.frame_current <= clip.frames:
            scene.frame_current = 1
    if clip.fps > 0:
        # Blender's rate is an integer over a base: 29.97 = 30 / 1.001.
        scene.render.fps = max(1, round(clip.fps))
        scene.render.fps_base = scene.render.fps / clip.fps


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


# -- Frames: Blender frame = clip frame + 1 ---------------------------------------------------------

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


# -- Segments -------------------------------------------------------------------------------------

def segments_of(entry) -> list[Segment]:
    return [Segment(s.label, s.start, s.end) for s in entry.segments]


def store_segments(entry, segments: list[Segment], active: int | None = None) -> None:
    entry.segments.clear()
    for segment in segments:
        item = entry.segments.add()
        item.label, item.start, item.end = segment.label, segment.start, segment.end
    if active is not None:
        entry.active_segment_index = max(0, min(active, len(segments) - 1))
    elif entry.active_segment_index >= len(segments):
        entry.active_segment_index = max(0, len(segments) - 1)


def labels_record(entry) -> dict:
    """The sidecar's "labels" record for the entry's segments."""
    return {"edited": entry.labels_edited, "segments": [s.to_json() for s in segments_of(entry)]}


def labelled_entries(scene) -> list:
    return [e for e in scene.courtside.clips if (e.analyzed or e.labels_edited) and e.frames > 0 and e.fps > 0]


def library_statistics(scene) -> list[dict]:
    """Table 1 rows (label, minutes, share) over the library's analysed or labelled clips."""
    per_clip = [(values_from_segments(segments_of(e), e.frames), e.fps) for e in labelled_entries(scene)]
    return label_statistics(per_clip)


def library_statistics_text(scene=None) -> str:
    """Table 1 as text, for scripts: `addon.blender.data.library.library_statistics_text()`."""
    scene = scene or bpy.context.scene
    count, total = len(labelled_entries(scene)), len(scene.courtside.clips)
    return f"{format_statistics(library_statistics(scene))}\n({count} of {total} clips labelled)"


# -- Contacts -------------------------------------------------------------------------------------

def contact_masks(intervals: dict, frames: int):
    """(F, 5) bool contacts in CONTACT_BONES order from sidecar-style intervals."""
    return np.stack([from_intervals(intervals.get(bone, []), frames) for bone in CONTACT_BONES], axis=1)


# -- Contact overrides (the user's "force on / off", clip frames, as in the sidecar) ---------------------

def overrides_of(entry) -> list[dict]:
    """The entry's contact overrides as sidecar records, in their order (a later one wins)."""
    return [{"bone": o.bone, "start": o.start, "end": o.end, "value": int(o.value)} for o in entry.contact_overrides]


def store_overrides(entry, overrides: list[dict]) -> None:
    entry.contact_overrides.clear()
    for record in overrides:
        item = entry.contact_overrides.add()
        item.bone, item.start, item.end = record["bone"], int(record["start"]), int(record["end"])
        item.value = bool(record["value"])
    if entry.active_override_index >= len(overrides):
        entry.active_override_index = max(0, len(overrides) - 1)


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


def parse_overrides(data, frames: int, source="") -> list[dict]:
    """Sidecar overrides checked against the clip: a known bone, 0 <= start <= end < frames."""
    if not isinstance(data, list):
        raise CourtsideError("contact overrides must be a list", source)
    out = []
    for i, record in enumerate(data):
        try:
            bone, start, end, value = record["bone"], int(record["start"]), int(record["end"]), bool(record["value"])
        except (KeyError, TypeError, ValueError):
            raise CourtsideError(f"contact override {i} needs bone, start, end and value", source) from None
        if bone not in CONTACT_BONES:
            raise CourtsideError(f"contact override {i}: unknown bone {bone!r} (one of {', '.join(CONTACT_BONES)})",
                                 source)
        if not 0 <= start <= end < frames:
            raise CourtsideError(f"contact override {i}: clip frames {start}-{end} are not inside the clip "
                                 f"(0-{frames - 1})", source)
        out.append({"bone": bone, "start": start, "end": end, "value": int(value)})
    return out


# -- Sidecars -------------------------------------------------------------------------------------

def sidecar_file(context, entry) -> Path:
    return sidecar_path(entry.filepath, prefs.sidecar_folder(context))


def read_entry_sidecar(context, entry) -> dict:
    """The entry's sidecar content, or a new one (errors for a damaged sidecar pass on)."""
    path = sidecar_file(context, entry)
    data = read_sidecar(path)
    if data is not None:
        return data
    if not Path(entry.filepath).is_file():
        raise CourtsideError("the clip's mocap file is gone; re-import it", entry.filepath)
    return new_sidecar(entry.filepath)


def write_entry_sidecar(path: Path, data: dict) -> str | None:
    """Write atomically; a warning (naming the folder) instead of an error when it cannot be written."""
    folder = path.parent
    if not folder.is_dir():
        return f"{folder}: sidecar not written (no such folder)"
    if not folder_is_writable(folder):
        return (f"{folder}: sidecar not written (read-only folder; set a Sidecar Folder in the "
                "Courtside preferences)")
    try:
        write_sidecar(path, data)
    except CourtsideError as error:
        return f"{folder}: sidecar not written ({error.problem})"
    return None


def save_labels(context, entry) -> str | None:
    """The entry's segments into its sidecar; returns a warning, or None."""
    path = sidecar_file(context, entry)
    data = read_entry_sidecar(context, entry)
    data["labels"] = labels_record(entry)
    return write_entry_sidecar(path, data)


# -- Import: what a sidecar already knows ------------------------------------------------------------

def load_from_sidecar(entry, sidecar: dict | None) -> list[str]:
    """Labels, contacts and contact overrides from a sidecar into a new library entry; returns warnings.

    A sidecar written for another frame count (the T-pose option changed, the file was edited) is
    not loaded: its frame numbers would point at other poses.
    """
    if not sidecar:
        return []
    frames = sidecar.get("frames")
    if frames is not None and frames != entry.frames:
        return [f"{entry.name}: sidecar labels and contacts are for {frames} frames, the clip has "
                f"{entry.frames}; not loaded (re-analyse the clip)"]
    warnings = []
    labels = sidecar.get("labels") or {}
    try:
        segments = parse_segments(labels.get("segments", []), entry.frames, entry.filepath)
    except CourtsideError as error:
        warnings.append(f"labels not loaded: {error}")
        segments = []
    store_segments(entry, segments, active=0)
    entry.labels_edited = bool(labels.get("edited")) and not warnings
    contacts = sidecar.get("contacts") or {}
    try:
        overrides = parse_overrides(contacts.get("overrides", []), entry.frames, entry.filepath)
    except CourtsideError as error:
        warnings.append(f"contact overrides not loaded: {error}")
        overrides = []
    store_overrides(entry, overrides)
    entry.contact_overrides_edited = False  # the sidecar's, as they are
    intervals = contacts.get("intervals") or {}
    entry.contacts_json = json.dumps({bone: intervals.get(bone, []) for bone in CONTACT_BONES if bone in intervals})
    if intervals and entry.armature is not None and entry.action is not None:
        anim.bake_contacts(entry.armature, entry.action, contact_masks(intervals, entry.frames))
    return warnings
