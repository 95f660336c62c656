"""What a library entry keeps of a clip's analysis and labels, and its sidecar file.

The library entry (props.COURTSIDE_PG_clip) holds the label segments and contact intervals so the
panel can show them without reading files; the sidecar next to the mocap (or in the preferences'
sidecar folder) holds the same, so they survive outside the .blend. This module converts between
the two and writes sidecars with one rule everywhere: atomically, and a read-only folder is a
warning naming the folder, never a failure.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..core.contacts import CONTACT_BONES, from_intervals
from ..core.errors import CourtsideError
from ..core.labels import Segment, parse_segments
from ..core.sidecar import folder_is_writable, new_sidecar, read_sidecar, sidecar_path, write_sidecar
from . import curves, prefs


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
        curves.bake_contacts(entry.armature, entry.action, contact_masks(intervals, entry.frames))
    return warnings
