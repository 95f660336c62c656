"""The analysis of a library clip (contacts, ball, labels and local phases) into Blender, for
`courtside.analyze_clip` (ops.analysis_ops) and the contact-override edits.

Per clip, in two stages so a failure leaves nothing half-written:
1. compute (no Blender data changed): the core Clip of the library entry, the ball track when the
   user edited the ball object, `core.analysis.analyze_clip`, the new sidecar content;
2. apply: the ball object, the contact and phase F-curves in the clip's Action, the segments on
   the library entry, then the sidecar (atomically; a read-only folder is a warning).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ...core.analysis import ClipAnalysis, analyze_clip, sidecar_with_analysis
from ...core.clip import Clip
from ...core.contacts import CONTACT_BONES, ContactSettings, intervals
from ...core.errors import CourtsideError
from ...core.library import load_clip, prepare_clip
from ...core.roles import missing_roles
from ..data import anim, ball, convert, library, prefs
from .errors import unexpected


@dataclass
class ClipResult:
    """What stage 1 computed for one entry; nothing of it is in Blender yet."""

    analysis: ClipAnalysis
    sidecar_file: Path
    sidecar: dict
    ball_track: np.ndarray | None  # to key on the ball object; None when the object was the source
    warnings: list[str] = field(default_factory=list)
    infos: list[str] = field(default_factory=list)  # the analysis' notes (a bone never in contact, ...)


def _ranges_text(runs) -> str:
    """Clip-frame runs as Blender frame ranges: [[0, 9], [20, 20]] -> "1-10, 21"."""
    return ", ".join(f"{s + 1}-{e + 1}" if e > s else f"{s + 1}" for s, e in runs)


# -- Stage 1: compute -------------------------------------------------------------------------------------

def _with_entry_roles(clip: Clip, entry) -> Clip:
    """The roles the user set on the library entry win over the detected ones."""
    roles = {k: v for k, v in entry.roles.items() if v}
    unknown = sorted({v for v in roles.values() if isinstance(v, str) and v not in clip.skeleton.names})
    if unknown:
        raise CourtsideError(f"the clip's roles name joints that are not in it: {', '.join(unknown)}",
                             entry.filepath)
    return replace(clip, roles={**clip.roles, **roles})


def _sampled_fbx_clip(context, entry, sidecar: dict, side_file: Path) -> Clip:
    """An FBX clip is what its armature plays: sample the entry's Action on it (T-pose already gone)."""
    obj = entry.armature
    anim_data = obj.animation_data
    previous = (anim_data.action, getattr(anim_data, "action_slot", None)) if anim_data else (None, None)
    anim.assign_action(obj, entry.action)
    try:
        clip = convert.clip_from_armature(context.scene, obj, range(1, entry.frames + 1), entry.fps, entry.name,
                                          entry.filepath)
    finally:
        if previous[0] is not None and previous[0] != entry.action:
            anim.assign_action(obj, previous[0])
    return prepare_clip(clip, sidecar, remove_tpose=False, sidecar_file=side_file)


def core_clip(context, entry, sidecar: dict, side_file: Path) -> Clip:
    """The library entry as a core Clip (frames 0..F-1 = Blender frames 1..F)."""
    if entry.armature is None or entry.action is None:
        raise CourtsideError(f"clip '{entry.name}' has lost its armature or Action; re-import it", entry.filepath)
    path = Path(entry.filepath)
    if path.suffix.lower() == ".fbx":
        clip = _sampled_fbx_clip(context, entry, sidecar, side_file)
    else:
        # The same T-pose choice as the import: a removed frame was found (tpose_frame >= 0).
        clip = load_clip(path, remove_tpose=entry.tpose_frame >= 0, sidecar_folder=prefs.sidecar_folder(context))
    if clip.frames != entry.frames:
        raise CourtsideError(f"the file has {clip.frames} motion frames, the library entry {entry.frames}; "
                             "re-import the clip", path)
    clip = _with_entry_roles(clip, entry)
    missing = missing_roles(clip.roles)
    if missing:
        raise CourtsideError(f"bone roles missing: {', '.join(missing)} (no joint was recognised as them; "
                             "set them in the clip's Roles, or in its sidecar)", path)
    return clip


def edited_ball_track(context, entry) -> tuple[np.ndarray, object] | None:
    """(track (F, 3), object) from the clip's ball object when the user edited it (or chose it as the
    ball source before), else None. Frames without a position are an error naming them."""
    obj = ball.find_ball(entry)
    if obj is None or not (ball.is_edited(obj) or entry.ball_source.startswith("object")):
        return None
    track = ball.sample_world_track(context.scene, obj, entry.frames)
    if track is None:
        raise CourtsideError(f"ball object '{obj.name}' has no animated location; key it, or analyse "
                             "without Use Ball Object", entry.filepath)
    missing = np.isnan(track).any(axis=1)
    if missing.any():
        raise CourtsideError(f"ball object '{obj.name}' has no position at frames {_ranges_text(intervals(missing))} "
                             "(hidden, outside its keys or not a number); key and show it there, or analyse "
                             "without Use Ball Object", entry.filepath)
    return track, obj


def _ball_record(sidecar: dict, clip: Clip, ball_obj) -> dict:
    """The sidecar's ball record for this run: "object" when the object was the source; a solve
    after an object source turns it back to "auto"."""
    record = dict(sidecar.get("ball") or {})
    if ball_obj is not None:
        return {"source": "object", "object": ball_obj.name}
    if record.get("source") == "object" and clip.ball is None:
        return {"source": "auto"}
    return record


def _settings_note(sidecar: dict, settings: ContactSettings) -> str | None:
    """When the sidecar's contact thresholds differ from the library's (which win), which ones."""
    stored = (sidecar.get("contacts") or {}).get("settings")
    if not stored:
        return None
    old = ContactSettings.from_json(stored)
    changed = [f"{k} {getattr(old, k):g} -> {v:g}" for k, v in settings.to_json().items() if getattr(old, k) != v]
    return f"contact thresholds from the library, not the sidecar: {', '.join(changed)}" if changed else None


def compute(context, entry, use_ball_object: bool, overrides: list[dict] | None = None) -> ClipResult:
    """Stage 1 for one entry: no Blender data or file is changed (FBX sampling restores the frame).

    overrides: the contact overrides to analyse with (an edit not stored yet); else the entry's when
    the user edited them in Blender, else the sidecar's."""
    side_file = library.sidecar_file(context, entry)
    sidecar = library.read_entry_sidecar(context, entry)
    if entry.labels_edited:  # the user's segments in Blender win, even when the sidecar could not be written
        sidecar["labels"] = library.labels_record(entry)
    if overrides is None and entry.contact_overrides_edited:  # the same for contact overrides
        overrides = library.overrides_of(entry)
    if overrides is not None:
        sidecar["contacts"] = {**(sidecar.get("contacts") or {}), "overrides": overrides}
    clip = core_clip(context, entry, sidecar, side_file)
    edited = edited_ball_track(context, entry) if use_ball_object else None
    ball_obj = None
    if edited is not None:
        track, ball_obj = edited
        clip = replace(clip, ball=track, ball_source=f"object:{ball_obj.name}")
    sidecar["ball"] = _ball_record(sidecar, clip, ball_obj)
    settings = context.scene.courtside.contact_settings.to_core()  # the library's thresholds win
    note = _settings_note(sidecar, settings)
    analysis = analyze_clip(clip, sidecar, settings)
    result = ClipResult(analysis, side_file, sidecar_with_analysis(sidecar, analysis, settings),
                        ball_track=None if ball_obj is not None else _track_to_key(analysis))
    solution = analysis.ball_solution
    if solution is not None and solution.unsolved:
        result.warnings.append(f"{entry.name}: ball not solved over frames {_ranges_text(solution.unsolved)}; "
                               "no ball there (key the ball object to fill in)")
    result.infos += [f"{entry.name}: {n}" for n in analysis.notes if not n.startswith("ball not solved")]
    if note:
        result.infos.append(f"{entry.name}: {note}")
    return result


def _track_to_key(analysis: ClipAnalysis) -> np.ndarray:
    if analysis.ball is None:
        return np.full((analysis.clip.frames, 3), np.nan)
    return analysis.ball


# -- Stage 2: apply ------------------------------------------------------------------------------------------

def _ball_source_text(analysis: ClipAnalysis) -> str:
    if analysis.ball_solution is None:
        return analysis.clip.ball_source
    return f"solved {100 * analysis.ball_solution.solved_fraction:.0f}%"


def apply(context, entry, result: ClipResult) -> None:
    """Stage 2: write the result into Blender and the sidecar (a sidecar problem joins the warnings)."""
    analysis = result.analysis
    if result.ball_track is not None:
        ball.write_track(context.scene, entry, result.ball_track)
    anim.bake_contacts(entry.armature, entry.action, analysis.contacts)
    if analysis.phases is not None:
        anim.bake_phases(entry.armature, entry.action, analysis.phases.vectors)
    else:  # a clip too short for local phases keeps its ball, contacts and labels
        result.warnings.append(f"{entry.name}: no local phases ({analysis.phases_missing})")
    library.store_segments(entry, analysis.segments)
    entry.labels_edited = analysis.labels_edited
    entry.contacts_json = json.dumps({bone: intervals(analysis.contacts[:, k])
                                      for k, bone in enumerate(CONTACT_BONES)})
    entry.ball_source = _ball_source_text(analysis)
    library.store_overrides(entry, result.sidecar["contacts"]["overrides"])
    entry.analyzed = True
    warning = library.write_entry_sidecar(result.sidecar_file, result.sidecar)
    if warning:
        result.warnings.append(warning)


def analyse_entry(context, entry, use_ball_object: bool, overrides: list[dict] | None = None) -> ClipResult:
    """Compute then apply for one entry. A CourtsideError (bad input) comes from stage 1, so nothing
    was changed; an unexpected failure is reported the same way (Ctrl Z undoes a partial stage 2)."""
    try:
        result = compute(context, entry, use_ball_object, overrides)
        apply(context, entry, result)
    except CourtsideError:
        raise
    except Exception as error:  # a bug or a Blender failure: a report, not a traceback in the UI
        raise unexpected(error, entry.filepath) from None
    return result
