"""The Blender side of the analysis: ball object, contact / phase F-curves, label segments and edits.

In-process bpy, a factory-empty scene per test. The BVH files are copied into tmp_path first, so
sidecars are written there and never into ../shared. Blender's values are compared with core's
analysis of the same file.
"""
from __future__ import annotations

import json
import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

import bpy  # noqa: E402

import addon  # noqa: E402
from addon.blender.data import anim, ball as ball_object, library as clip_library, prefs  # noqa: E402
from addon.blender.ops import analysis_ops  # noqa: E402
from addon.blender.ui import analysis_panels  # noqa: E402
from addon.core.analysis import analyze_clip  # noqa: E402
from addon.core.ballsolve import solve_ball  # noqa: E402
from addon.core.contacts import CONTACT_BONES, ContactSettings, body_points, intervals  # noqa: E402
from addon.core.labels import (Segment, clear_label, delete_segment, format_statistics, label_statistics,  # noqa: E402
                               merge_segments, set_label, split_segment, values_from_segments)
from addon.core.library import load_clip  # noqa: E402
from addon.core.sidecar import read_sidecar  # noqa: E402

from blender_fixtures import empty_scene, registered  # noqa: E402,F401

pytestmark = pytest.mark.blender

CLIPS = ("06_02.bvh", "06_14.bvh", "06_01.bvh")
VALUE_TOLERANCE = 1e-5  # float32 keys of values below ~10


@pytest.fixture
def clips(tmp_path, cmu) -> Path:
    """A writable folder with copies of the CMU clips the tests use."""
    for name in CLIPS:
        shutil.copyfile(cmu / name, tmp_path / name)
    return tmp_path


def import_clip(folder: Path, *names: str):
    assert bpy.ops.courtside.import_clips(files=[{"name": n} for n in names], directory=f"{folder}/") == {'FINISHED'}
    return bpy.context.scene.courtside.clips[-1]


def core_analysis(path: Path):
    clip = load_clip(path)
    return clip, analyze_clip(clip, read_sidecar(path.with_suffix(".courtside.json")))


def fcurves_of(action):
    return anim.channelbag(action, create=True).fcurves


def curve_values(fcurve) -> np.ndarray:
    co = np.empty(2 * len(fcurve.keyframe_points), dtype=np.float32)
    fcurve.keyframe_points.foreach_get("co", co)
    return co.reshape(-1, 2)


def location_curves(obj):
    bag = anim.channelbag(obj.animation_data.action, create=True)
    return [bag.fcurves.find("location", index=i) for i in range(3)]


def hand_contacts_in_blender(entry, frames) -> np.ndarray:
    found = anim.property_curves(entry.action)
    return np.array([[found[anim.contact_property(b)].evaluate(f) for b in ("left_hand", "right_hand")]
                     for f in frames])


def segments_of(entry) -> list[Segment]:
    return [Segment(s.label, s.start, s.end) for s in entry.segments]


def sidecar_of(path: Path) -> dict:
    return read_sidecar(path.with_suffix(".courtside.json"))


def courtside_markers(scene) -> set:
    return {(m.name, m.frame) for m in scene.timeline_markers if m.name.startswith(clip_library.MARKER_PREFIX)}


def expected_markers(segments) -> set:
    return {(clip_library.MARKER_PREFIX + s.label, s.start + 1) for s in segments}


# -- Analysing a clip ----------------------------------------------------------------------------------------

def test_analysis_bakes_ball_contacts_phases_labels_and_sidecar(clips, empty_scene):
    entry = import_clip(clips, "06_02.bvh")
    assert bpy.ops.courtside.analyze_clip() == {'FINISHED'}
    clip, analysis = core_analysis(clips / "06_02.bvh")
    frames = np.arange(1, clip.frames + 1)

    # The ball: a 0.12 m sphere in the Courtside collection, keyed at every frame like solve_ball.
    solved = solve_ball(body_points(clip, ContactSettings()), clip.fps).positions
    ball = entry.ball_object
    assert ball is not None and ball.name == "06_02 Ball" and ball.type == 'MESH'
    assert ball.users_collection[0].name == "Courtside"
    radius = np.linalg.norm(np.array([v.co for v in ball.data.vertices]), axis=1)
    assert np.allclose(radius, 0.12, atol=1e-6)
    for axis, fcurve in enumerate(location_curves(ball)):
        keys = curve_values(fcurve)
        assert np.array_equal(keys[:, 0], frames)
        assert np.abs(keys[:, 1] - solved[:, axis]).max() < VALUE_TOLERANCE

    # Contacts and phases: custom-property curves in the clip's own Action, equal to core.
    rig = entry.armature
    assert rig.animation_data.action == entry.action
    found = anim.property_curves(entry.action)
    assert len(found) == 3 * len(CONTACT_BONES)
    sample = np.linspace(0, clip.frames - 1, 37).astype(int)
    for k, bone in enumerate(CONTACT_BONES):
        contact = found[anim.contact_property(bone)]
        assert {p.interpolation for p in contact.keyframe_points} == {'CONSTANT'}
        assert np.array_equal(curve_values(contact)[:, 1], analysis.contacts[:, k])
        sin_curve, cos_curve = (found[p] for p in anim.phase_properties(bone))
        for f in sample:
            assert abs(sin_curve.evaluate(f + 1) - analysis.phases.vectors[f, k, 0]) < VALUE_TOLERANCE
            assert abs(cos_curve.evaluate(f + 1) - analysis.phases.vectors[f, k, 1]) < VALUE_TOLERANCE
        ui = rig.id_properties_ui(anim.contact_property(bone)).as_dict()
        assert (ui["min"], ui["max"]) == (0.0, 1.0)
    empty_scene.frame_set(301)  # the properties themselves follow the curves (drivers read them)
    prop = anim.phase_properties("right_hand")[0]
    assert abs(rig[prop] - analysis.phases.vectors[300, 3, 0]) < VALUE_TOLERANCE

    # Segments on the entry, markers on the timeline, the sidecar next to the copied BVH.
    assert segments_of(entry) == analysis.segments and not entry.labels_edited and entry.analyzed
    assert courtside_markers(empty_scene) == expected_markers(analysis.segments)
    side = sidecar_of(clips / "06_02.bvh")
    assert side["labels"] == {"edited": False, "segments": [s.to_json() for s in analysis.segments]}
    assert side["contacts"]["intervals"] == {b: intervals(analysis.contacts[:, k])
                                             for k, b in enumerate(CONTACT_BONES)}
    assert side["ball"]["source"] == "auto" and side["ball"]["solved"] is True

    # Re-analysis reuses the ball object and replaces the curves.
    assert bpy.ops.courtside.analyze_clip() == {'FINISHED'}
    assert [o.name for o in bpy.data.objects if o.name.endswith("Ball")] == ["06_02 Ball"]
    assert len(anim.property_curves(entry.action)) == 15
    assert len(location_curves(ball)[0].keyframe_points) == clip.frames


def test_edited_ball_object_becomes_the_ball(clips):
    entry = import_clip(clips, "06_02.bvh")
    bpy.ops.courtside.analyze_clip()
    edited = range(200, 341)  # Blender frames with right-hand contacts
    before = hand_contacts_in_blender(entry, edited)
    assert before[:, 1].sum() > 20
    for fcurve in location_curves(entry.ball_object)[:1]:  # x: 50 m away over the range
        keys = curve_values(fcurve)
        inside = (keys[:, 0] >= edited.start) & (keys[:, 0] < edited.stop)
        keys[inside, 1] += 50.0
        fcurve.keyframe_points.foreach_set("co", keys.ravel())
        fcurve.update()
    assert ball_object.is_edited(entry.ball_object)

    assert bpy.ops.courtside.analyze_clip(use_ball_object=True) == {'FINISHED'}
    assert not hand_contacts_in_blender(entry, edited).any()
    side = sidecar_of(clips / "06_02.bvh")
    assert side["ball"] == {"source": "object", "object": "06_02 Ball"}
    assert entry.ball_source == "object:06_02 Ball"
    assert curve_values(location_curves(entry.ball_object)[0])[250, 1] > 40  # the edit was kept

    # Without the object the ball is solved again and the object re-keyed.
    assert bpy.ops.courtside.analyze_clip(use_ball_object=False) == {'FINISHED'}
    assert np.array_equal(hand_contacts_in_blender(entry, edited), before)
    assert sidecar_of(clips / "06_02.bvh")["ball"]["source"] == "auto"
    assert not ball_object.is_edited(entry.ball_object)


def test_ball_object_with_frames_missing_is_an_error(clips):
    entry = import_clip(clips, "06_02.bvh")
    bpy.ops.courtside.analyze_clip()
    for fcurve in location_curves(entry.ball_object):
        points = fcurve.keyframe_points
        for _ in range(121):  # keys only up to frame 600
            points.remove(points[len(points) - 1])
    side = (clips / "06_02.courtside.json").read_bytes()
    with pytest.raises(RuntimeError, match=r"ball object '06_02 Ball' has no position at frames 601-721"):
        bpy.ops.courtside.analyze_clip()
    assert (clips / "06_02.courtside.json").read_bytes() == side


def test_unknown_ball_frames_get_no_keys_and_hide_the_ball(clips, empty_scene):
    entry = import_clip(clips, "06_02.bvh")
    positions = np.tile([1.0, 2.0, 0.5], (entry.frames, 1))
    positions[100:200] = np.nan  # clip frames 100-199 = Blender frames 101-200
    obj = ball_object.write_track(empty_scene, entry, positions)
    keyed = curve_values(location_curves(obj)[0])[:, 0]
    assert len(keyed) == entry.frames - 100 and not ((keyed >= 101) & (keyed <= 200)).any()
    empty_scene.frame_set(150)
    assert obj.hide_viewport and obj.hide_render
    empty_scene.frame_set(201)
    assert not obj.hide_viewport
    assert not ball_object.is_edited(obj)
    track = ball_object.sample_world_track(empty_scene, obj, entry.frames)
    assert np.isnan(track[100:200]).all() and np.allclose(track[:100], [1.0, 2.0, 0.5])

    location_curves(obj)[2].keyframe_points[0].co.y = 0.6  # edited, but still unknown over 101-200
    with pytest.raises(RuntimeError, match="no position at frames 101-200"):
        bpy.ops.courtside.analyze_clip()
    assert not entry.analyzed


def test_fbx_clip_is_analysed_from_its_armature(tmp_path, clips):
    clip = load_clip(clips / "06_02.bvh")
    bpy.context.scene.render.fps = 120
    bpy.ops.import_anim.bvh(filepath=str(clips / "06_02.bvh"), global_scale=clip.unit_scale,
                            rotate_mode='QUATERNION', frame_start=1)
    assert bpy.ops.export_scene.fbx(filepath=str(tmp_path / "dribble.fbx"), object_types={'ARMATURE'},
                                    add_leaf_bones=False, bake_anim=True, bake_anim_simplify_factor=0.0) == {'FINISHED'}
    bpy.ops.wm.read_factory_settings(use_empty=True)
    entry = import_clip(tmp_path, "dribble.fbx")
    assert bpy.ops.courtside.analyze_clip() == {'FINISHED'}
    _, analysis = core_analysis(clips / "06_02.bvh")
    blender = hand_contacts_in_blender(entry, range(1, entry.frames + 1))
    assert np.mean(blender != analysis.contacts[:, 2:4]) < 0.01  # the same motion, sampled from the armature
    assert entry.ball_object is not None and (tmp_path / "dribble.courtside.json").is_file()


# -- Labels --------------------------------------------------------------------------------------------------

def test_label_edits_are_kept_saved_reanalysed_and_reimported(clips, empty_scene):
    entry = import_clip(clips, "06_14.bvh")
    bpy.ops.courtside.analyze_clip()
    expected = segments_of(entry)
    empty_scene.timeline_markers.new("mine", frame=5)  # not Courtside's: left alone

    empty_scene.use_preview_range = True
    empty_scene.frame_preview_start, empty_scene.frame_preview_end = 11, 41
    assert bpy.ops.courtside.label_set(label='shoot') == {'FINISHED'}
    expected = set_label(expected, "shoot", 10, 40)
    assert segments_of(entry) == expected and entry.labels_edited
    empty_scene.use_preview_range = False

    entry.active_segment_index = expected.index(Segment("shoot", 10, 40))
    empty_scene.frame_current = 21
    assert bpy.ops.courtside.label_split() == {'FINISHED'}
    expected = split_segment(expected, expected.index(Segment("shoot", 10, 40)), 20)
    assert segments_of(entry) == expected
    assert entry.segments[entry.active_segment_index].end == 19

    assert bpy.ops.courtside.label_merge() == {'FINISHED'}
    index = expected.index(Segment("shoot", 10, 19))
    expected = merge_segments(expected, index, index + 1)
    assert segments_of(entry) == expected and Segment("shoot", 10, 40) in expected

    entry.active_segment_index = expected.index(Segment("shoot", 10, 40))
    assert bpy.ops.courtside.label_delete() == {'FINISHED'}
    expected = delete_segment(expected, expected.index(Segment("shoot", 10, 40)))
    assert segments_of(entry) == expected

    assert bpy.ops.courtside.label_clear(label='ALL', start=1, end=10) == {'FINISHED'}
    expected = clear_label(expected, None, 0, 9)
    assert segments_of(entry) == expected and min(s.start for s in expected) == 10

    side = sidecar_of(clips / "06_14.bvh")
    assert side["labels"] == {"edited": True, "segments": [s.to_json() for s in expected]}
    assert courtside_markers(empty_scene) == expected_markers(expected)
    assert ("mine", 5) in {(m.name, m.frame) for m in empty_scene.timeline_markers}

    # Re-analysis keeps the user's segments.
    assert bpy.ops.courtside.analyze_clip() == {'FINISHED'}
    assert segments_of(entry) == expected and entry.labels_edited
    assert sidecar_of(clips / "06_14.bvh")["labels"]["segments"] == [s.to_json() for s in expected]

    # Re-import (a new scene): the sidecar brings them back, and the contacts.
    bpy.ops.wm.read_factory_settings(use_empty=True)
    entry = import_clip(clips, "06_14.bvh")
    assert segments_of(entry) == expected and entry.labels_edited
    assert courtside_markers(bpy.context.scene) == expected_markers(expected)
    contacts = json.loads(entry.contacts_json)
    assert contacts == sidecar_of(clips / "06_14.bvh")["contacts"]["intervals"]
    found = anim.property_curves(entry.action)
    assert sorted(found) == sorted(anim.contact_property(b) for b in CONTACT_BONES)


def test_label_set_uses_the_current_frame_or_explicit_frames(clips, empty_scene):
    entry = import_clip(clips, "06_02.bvh")
    empty_scene.frame_current = 7
    assert bpy.ops.courtside.label_set(label='hold') == {'FINISHED'}
    assert segments_of(entry) == [Segment("hold", 6, 6)]
    assert bpy.ops.courtside.label_set(label='hold', start=8, end=20) == {'FINISHED'}
    assert segments_of(entry) == [Segment("hold", 6, 19)]
    with pytest.raises(RuntimeError, match="outside the clip"):
        bpy.ops.courtside.label_set(label='move', start=900, end=950)
    assert entry.labels_edited and sidecar_of(clips / "06_02.bvh")["labels"]["edited"] is True


def test_number_keys_in_the_dope_sheet_set_labels():
    keyconfig = bpy.context.window_manager.keyconfigs.addon
    if keyconfig is None:
        pytest.skip("no add-on key configuration in this Blender")
    items = [i for i in keyconfig.keymaps["Dopesheet"].keymap_items if i.idname == "courtside.label_set"]
    assert [(i.type, i.properties.label) for i in items] == [
        ("ONE", "stand"), ("TWO", "move"), ("THREE", "dribble"), ("FOUR", "hold"), ("FIVE", "shoot")]


# -- All clips, Table 1 --------------------------------------------------------------------------------------

def test_all_clips_and_library_statistics(clips, capfd):
    import_clip(clips, "06_02.bvh", "06_14.bvh", "06_01.bvh")
    assert bpy.ops.courtside.analyze_clip(all_clips=True) == {'FINISHED'}
    library = bpy.context.scene.courtside
    assert all(e.analyzed for e in library.clips)

    # 06_01 is a walk: no ball to find. Reported with its Blender frames; no ball object made.
    assert "06_01: ball not solved over frames 1-494; no ball there (key the ball object to fill in)" in \
        analysis_ops.last_warnings
    assert "06_01: ball not solved over frames 1-494" in capfd.readouterr().out
    walk = library.clips["06_01"]
    assert walk.ball_object is None and bpy.data.objects.get("06_01 Ball") is None
    assert not hand_contacts_in_blender(walk, range(1, walk.frames + 1)).any()
    assert sidecar_of(clips / "06_01.bvh")["ball"]["unsolved"] == [[0, 493]]
    # Only the active clip's ball is shown.
    balls = [library.clips[name].ball_object for name in ("06_02", "06_14")]
    assert [b.hide_get() for b in balls] == [True, True]
    library.active_clip_index = 0
    assert [b.hide_get() for b in balls] == [False, True]
    # The markers follow the active clip.
    assert courtside_markers(bpy.context.scene) == expected_markers(segments_of(library.clips[0]))
    library.active_clip_index = 1
    assert courtside_markers(bpy.context.scene) == expected_markers(segments_of(library.clips[1]))

    per_clip = []
    for name in ("06_02.bvh", "06_14.bvh", "06_01.bvh"):
        clip, analysis = core_analysis(clips / name)
        per_clip.append((values_from_segments(analysis.segments, clip.frames), clip.fps))
    assert clip_library.library_statistics(bpy.context.scene) == label_statistics(per_clip)
    text = clip_library.library_statistics_text()
    assert text == format_statistics(label_statistics(per_clip)) + "\n(3 of 3 clips labelled)"
    assert f"{(721 + 479 + 494) / 120 / 60:.2f}min" in text.splitlines()[1]


# -- Bad input -----------------------------------------------------------------------------------------------

def test_missing_bone_roles_are_a_clear_error_and_change_nothing(clips):
    text = (clips / "06_02.bvh").read_text()
    (clips / "paws.bvh").write_text(re.sub(r"JOINT (Left|Right)Hand\s*\n", r"JOINT \1Paw\n", text))
    entry = import_clip(clips, "paws.bvh")
    side = (clips / "paws.courtside.json").read_bytes()
    curves_before = len(fcurves_of(entry.action))
    objects = sorted(o.name for o in bpy.data.objects)
    with pytest.raises(RuntimeError, match=r"paws\.bvh: bone roles missing: left_hand, right_hand"):
        bpy.ops.courtside.analyze_clip()
    assert (clips / "paws.courtside.json").read_bytes() == side
    assert sorted(o.name for o in bpy.data.objects) == objects and entry.ball_object is None
    assert len(fcurves_of(entry.action)) == curves_before
    assert len(entry.segments) == 0 and not entry.analyzed
    assert "left_hand" in analysis_ops.last_errors[0]


def test_read_only_sidecar_folder_is_a_warning(clips, tmp_path, monkeypatch):
    folder = tmp_path / "sidecars"
    folder.mkdir()
    folder.chmod(0o555)
    monkeypatch.setattr(prefs.DEFAULTS, "sidecar_folder", str(folder))
    try:
        entry = import_clip(clips, "06_02.bvh")
        assert bpy.ops.courtside.analyze_clip() == {'FINISHED'}
        assert entry.analyzed and entry.ball_object is not None
        assert any(str(folder) in w and "read-only" in w for w in analysis_ops.last_warnings)
        assert bpy.ops.courtside.label_set(label='shoot', start=1, end=5) == {'FINISHED'}
        assert list(folder.iterdir()) == [] and not (clips / "06_02.courtside.json").exists()
        # The labels live in Blender meanwhile, and re-analysis keeps them.
        assert bpy.ops.courtside.analyze_clip() == {'FINISHED'}
        assert Segment("shoot", 0, 4) in segments_of(entry) and entry.labels_edited
    finally:
        folder.chmod(0o755)


def test_analyze_needs_an_active_clip():
    assert not bpy.ops.courtside.analyze_clip.poll()
    assert not bpy.ops.courtside.label_set.poll()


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


def test_panels_draw_for_an_analysed_clip(clips):
    import_clip(clips, "06_02.bvh")
    bpy.ops.courtside.analyze_clip()
    log = []
    for panel in (analysis_panels.COURTSIDE_PT_analysis, analysis_panels.COURTSIDE_PT_labels,
                  analysis_panels.COURTSIDE_PT_library_statistics):
        assert panel.poll(bpy.context)
        panel.draw(type("Drawn", (), {"layout": LayoutRecorder(log)})(), bpy.context)
    assert {"courtside.analyze_clip", "courtside.label_set", "courtside.label_clear", "courtside.label_split",
            "courtside.label_merge", "courtside.label_delete"} <= set(log)
    assert all(hasattr(bpy.ops.courtside, idname.split(".")[1]) for idname in log)


# -- Registration --------------------------------------------------------------------------------------------

def test_register_unregister_register_removes_keymaps(clips):
    keyconfig = bpy.context.window_manager.keyconfigs.addon

    def our_keys():
        if keyconfig is None or "Dopesheet" not in keyconfig.keymaps:
            return []
        return [i.type for i in keyconfig.keymaps["Dopesheet"].keymap_items if i.idname.startswith("courtside.")]

    addon.unregister()
    assert our_keys() == []
    assert not hasattr(bpy.types, "COURTSIDE_OT_analyze_clip") and not hasattr(bpy.types, "COURTSIDE_PT_labels")
    addon.register()
    assert our_keys() == ([] if keyconfig is None else ["ONE", "TWO", "THREE", "FOUR", "FIVE"])
    assert bpy.types.COURTSIDE_PT_labels.bl_category == "Courtside"
    import_clip(clips, "06_02.bvh")
    assert bpy.ops.courtside.label_set(label='move', start=1, end=3) == {'FINISHED'}


def test_a_clip_too_short_for_phases_is_analysed_without_them(tmp_path, cmu):
    from test_cli import _first_frames

    _first_frames(cmu / "06_02.bvh", tmp_path / "short.bvh", 56)
    entry = import_clip(tmp_path, "short.bvh")
    assert bpy.ops.courtside.analyze_clip() == {'FINISHED'}
    found = anim.property_curves(entry.action)
    assert len(found) == len(CONTACT_BONES)  # the contact curves, no phase curves
    assert entry.analyzed and sidecar_of(tmp_path / "short.bvh")["phases"]["missing"]
