"""Contacts in Blender: the library's contact thresholds, and contact overrides (force on / off).

In-process bpy, a factory-empty scene per test, the BVH copied into tmp_path first (sidecars are
written there, never into ../shared). 06_14 (479 frames) keeps each analysis near a second.
"""
from __future__ import annotations

import json
import shutil
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

import bpy  # noqa: E402

from addon.blender.data import anim, library as clip_library  # noqa: E402
from addon.blender.ops import analysis_ops  # noqa: E402
from addon.blender.ui import analysis_panels  # noqa: E402
from addon.core.analysis import analyze_clip  # noqa: E402
from addon.core.contacts import CONTACT_BONES, ContactSettings, intervals  # noqa: E402
from addon.core.library import load_clip  # noqa: E402
from addon.core.sidecar import read_sidecar, write_sidecar  # noqa: E402

from blender_fixtures import empty_scene, registered  # noqa: E402,F401

pytestmark = pytest.mark.blender

CLIP = "06_14.bvh"


@pytest.fixture
def clips(tmp_path, cmu) -> Path:
    shutil.copyfile(cmu / CLIP, tmp_path / CLIP)
    return tmp_path


def import_clip(folder: Path):
    assert bpy.ops.courtside.import_clips(files=[{"name": CLIP}], directory=f"{folder}/") == {'FINISHED'}
    return bpy.context.scene.courtside.clips[-1]


def sidecar_file(folder: Path) -> Path:
    return folder / CLIP.replace(".bvh", ".courtside.json")


def contact_curves(entry) -> np.ndarray:
    """(F, 5) the keyed values of the clip's courtside_contact_<bone> curves, at Blender frames 1..F."""
    found = anim.property_curves(entry.action)
    out = []
    for bone in CONTACT_BONES:
        fcurve = found[anim.contact_property(bone)]
        co = np.empty(2 * len(fcurve.keyframe_points), dtype=np.float32)
        fcurve.keyframe_points.foreach_get("co", co)
        co = co.reshape(-1, 2)
        assert np.array_equal(co[:, 0], np.arange(1, entry.frames + 1))
        out.append(co[:, 1])
    return np.stack(out, axis=1)


def overrides_of(entry) -> list[tuple]:
    return [(o.bone, o.start, o.end, o.value) for o in entry.contact_overrides]


def preview(scene, start: int, end: int) -> None:
    scene.use_preview_range = True
    scene.frame_preview_start, scene.frame_preview_end = start, end


# -- Thresholds ------------------------------------------------------------------------------------------

def test_library_thresholds_drive_the_analysis_and_the_sidecar(clips):
    settings = bpy.context.scene.courtside.contact_settings
    names = {f.name for f in fields(ContactSettings)}
    assert names <= set(settings.bl_rna.properties.keys())
    assert settings.to_core() == ContactSettings()  # the reference defaults, exactly (not float32 noise)
    with pytest.raises(AttributeError, match="read-only"):
        settings.ball_radius = 0.2

    entry = import_clip(clips)
    assert bpy.ops.courtside.analyze_clip() == {'FINISHED'}
    before = contact_curves(entry)
    assert before[:, :2].sum() > 100  # the feet are planted much of the clip

    settings.foot_height = 0.001
    assert bpy.ops.courtside.analyze_clip() == {'FINISHED'}
    after = contact_curves(entry)
    expected = analyze_clip(load_clip(clips / CLIP), read_sidecar(sidecar_file(clips)),
                            ContactSettings(foot_height=0.001)).contacts
    assert np.array_equal(after, expected) and after[:, :2].sum() < before[:, :2].sum()
    assert np.array_equal(after[:, 2:], before[:, 2:])  # the hands and the ball do not depend on it
    stored = read_sidecar(sidecar_file(clips))["contacts"]["settings"]
    assert stored == {**ContactSettings().to_json(), "foot_height": 0.001}

    assert bpy.ops.courtside.contact_settings_reset() == {'FINISHED'}
    assert settings.to_core() == ContactSettings()

    # A sidecar with other thresholds: the library's win, and the analysis says so.
    data = read_sidecar(sidecar_file(clips))
    data["contacts"]["settings"]["foot_speed"] = 3.0
    write_sidecar(sidecar_file(clips), data)
    assert bpy.ops.courtside.analyze_clip() == {'FINISHED'}
    assert read_sidecar(sidecar_file(clips))["contacts"]["settings"] == ContactSettings().to_json()
    assert np.array_equal(contact_curves(entry), before)
    assert any("thresholds from the library" in i and "foot_height 0.001 -> 0.075" in i and
               "foot_speed 3 -> 1" in i for i in analysis_ops.last_infos)


# -- Overrides -------------------------------------------------------------------------------------------

def test_override_forces_contact_survives_reanalysis_and_reimport(clips, empty_scene):
    entry = import_clip(clips)
    assert bpy.ops.courtside.analyze_clip() == {'FINISHED'}
    automatic = contact_curves(entry)
    off = intervals(automatic[:, 0] == 0)
    start, end = max(off, key=lambda run: run[1] - run[0])  # the longest left-foot lift, clip frames
    assert end - start >= 10

    preview(empty_scene, start + 1, end + 1)  # Blender frames
    assert bpy.ops.courtside.contact_override(bone='left_foot', value=True) == {'FINISHED'}
    forced = contact_curves(entry)
    assert (forced[start:end + 1, 0] == 1).all()
    assert np.array_equal(np.delete(forced[:, 0], np.s_[start:end + 1]),
                          np.delete(automatic[:, 0], np.s_[start:end + 1]))
    assert np.array_equal(forced[:, 1], automatic[:, 1])
    assert overrides_of(entry) == [("left_foot", start, end, True)] and entry.contact_overrides_edited
    side = read_sidecar(sidecar_file(clips))
    assert side["contacts"]["overrides"] == [{"bone": "left_foot", "start": start, "end": end, "value": 1}]
    assert side["contacts"]["intervals"]["left_foot"] == intervals(forced[:, 0] > 0)
    assert json.loads(entry.contacts_json)["left_foot"] == intervals(forced[:, 0] > 0)

    # Off, on the current frame (no preview range): a contact frame of the right foot.
    empty_scene.use_preview_range = False
    planted = int(np.flatnonzero(automatic[:, 1])[0])
    empty_scene.frame_current = planted + 1
    assert bpy.ops.courtside.contact_override(bone='right_foot', value=False) == {'FINISHED'}
    assert contact_curves(entry)[planted, 1] == 0
    assert overrides_of(entry) == [("left_foot", start, end, True), ("right_foot", planted, planted, False)]

    # Clear the left foot's middle (explicit Blender frames): the override is split in two.
    middle = (start + end) // 2
    assert bpy.ops.courtside.contact_override_clear(bone='left_foot', start=middle + 1, end=middle + 3) == \
        {'FINISHED'}
    assert overrides_of(entry)[:2] == [("left_foot", start, middle - 1, True), ("left_foot", middle + 3, end, True)]
    values = contact_curves(entry)[:, 0]
    assert (values[middle:middle + 3] == automatic[middle:middle + 3, 0]).all() and values[start] == 1

    # Re-analysis keeps the overrides (the sidecar's, and the entry's list).
    expected = overrides_of(entry)
    assert bpy.ops.courtside.analyze_clip() == {'FINISHED'}
    assert overrides_of(entry) == expected and contact_curves(entry)[end, 0] == 1

    # Re-import into a new scene: the overrides come back from the sidecar, and the curves with them.
    curves_before = contact_curves(entry)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    entry = import_clip(clips)
    assert overrides_of(entry) == expected and not entry.contact_overrides_edited
    assert np.array_equal(contact_curves(entry), curves_before)
    assert bpy.ops.courtside.analyze_clip() == {'FINISHED'}
    assert overrides_of(entry) == expected

    # Clear every bone over the whole clip: the automatic contacts again.
    assert bpy.ops.courtside.contact_override_clear(bone='ALL', start=1, end=entry.frames) == {'FINISHED'}
    assert overrides_of(entry) == [] and np.array_equal(contact_curves(entry), automatic)
    assert read_sidecar(sidecar_file(clips))["contacts"]["overrides"] == []
    # Nothing left to clear: cancelled, no analysis, no undo step.
    assert bpy.ops.courtside.contact_override_clear(bone='ALL', start=1, end=5) == {'CANCELLED'}


def test_bad_override_is_a_clear_error_and_changes_nothing(clips):
    entry = import_clip(clips)
    assert bpy.ops.courtside.analyze_clip() == {'FINISHED'}
    side = sidecar_file(clips).read_bytes()
    before = contact_curves(entry)
    with pytest.raises(RuntimeError, match=r"frames 900-950 are outside the clip \(frames 1-479\)"):
        bpy.ops.courtside.contact_override(bone='left_foot', start=900, end=950)
    assert sidecar_file(clips).read_bytes() == side
    assert overrides_of(entry) == [] and not entry.contact_overrides_edited
    assert np.array_equal(contact_curves(entry), before)

    # A failing analysis (the mocap file is gone) stores nothing either.
    moved = clips / "moved.bvh"
    (clips / CLIP).rename(moved)
    with pytest.raises(RuntimeError):
        bpy.ops.courtside.contact_override(bone='ball', start=1, end=10)
    moved.rename(clips / CLIP)
    assert overrides_of(entry) == [] and sidecar_file(clips).read_bytes() == side

    # A sidecar override outside the clip is not loaded at import (a warning), the rest is.
    data = read_sidecar(sidecar_file(clips))
    data["contacts"]["overrides"] = [{"bone": "ball", "start": 470, "end": 600, "value": 1}]
    write_sidecar(sidecar_file(clips), data)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    entry = import_clip(clips)
    assert overrides_of(entry) == [] and len(entry.segments) > 0


def test_override_edits_join_trim_and_keep_the_later_one():
    frames = 100
    one = clip_library.set_override([], frames, "ball", 10, 20, True)
    two = clip_library.set_override(one, frames, "ball", 21, 30, True)  # touching, same value: joined
    assert two == [{"bone": "ball", "start": 10, "end": 30, "value": 1}]
    off = clip_library.set_override(two, frames, "ball", 15, 16, False)  # splits the on run
    assert [(o["start"], o["end"], o["value"]) for o in off] == [(10, 14, 1), (15, 16, 0), (17, 30, 1)]
    assert clip_library.clear_overrides(off, frames, "left_foot", 0, 99) == off
    assert clip_library.clear_overrides(off, frames, None, 12, 28) == [
        {"bone": "ball", "start": 10, "end": 11, "value": 1}, {"bone": "ball", "start": 29, "end": 30, "value": 1}]
    # Overlapping records (a hand-edited sidecar) keep their meaning: the later one wins, as in core.
    raw = [{"bone": "left_hand", "start": 0, "end": 50, "value": 1}, {"bone": "left_hand", "start": 40, "end": 60,
                                                                        "value": 0}]
    assert clip_library.overrides_from_masks(clip_library.override_masks(raw, frames)) == [
        {"bone": "left_hand", "start": 0, "end": 39, "value": 1}, {"bone": "left_hand", "start": 40, "end": 60,
                                                                    "value": 0}]


class LayoutRecorder:
    """Stands in for a UILayout outside a drawing region: accepts any call, records the operators."""

    def __init__(self, log):
        self._log = log

    def __getattr__(self, name):
        def call(*args, **kwargs):
            if name == "operator":
                self._log.append(args[0])
            return LayoutRecorder(self._log)
        return call


def test_contact_panels_draw_and_are_sub_panels_of_analysis(clips):
    entry = import_clip(clips)
    entry.contact_overrides.add().bone = "ball"
    log = []
    for panel in (analysis_panels.COURTSIDE_PT_contacts, analysis_panels.COURTSIDE_PT_contact_thresholds):
        assert panel.bl_parent_id == "COURTSIDE_PT_analysis" and panel.poll(bpy.context)
        panel.draw(type("Drawn", (), {"layout": LayoutRecorder(log)})(), bpy.context)
    assert analysis_panels.COURTSIDE_PT_contact_thresholds.bl_options == {'DEFAULT_CLOSED'}
    assert set(log) == {"courtside.contact_override", "courtside.contact_override_clear",
                        "courtside.contact_settings_reset"}
    assert all(hasattr(bpy.ops.courtside, idname.split(".")[1]) for idname in log)
    for idname in set(log):
        assert 'UNDO' in getattr(bpy.types, idname.replace("courtside.", "COURTSIDE_OT_")).bl_options
