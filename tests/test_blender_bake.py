"""Baking takes to Actions and NLA strips in Blender: a synthesis and an imported clip on a CMU armature,
checked against the take itself (world joint positions, signals, ball), re-baking, skeleton errors,
key reduction evaluated by Blender, the read-back Take, the operators and the exports."""
from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

import bpy  # noqa: E402

from addon.blender.data import anim, control_rig, convert, takes as take_data  # noqa: E402
from addon.blender.jobs import bake  # noqa: E402
from addon.blender.jobs.live import LiveSession  # noqa: E402
from addon.blender.ops import bake_ops, export_ops, live_ops  # noqa: E402
from addon.core.control_curves import load_control_preset  # noqa: E402
from addon.core.errors import CourtsideError  # noqa: E402
from addon.core.library import load_clip  # noqa: E402
from addon.core.skeleton import Skeleton  # noqa: E402
from addon.core.synthesis import synthesize  # noqa: E402

pytestmark = pytest.mark.blender

from blender_fixtures import CLIP, armature, bundle, library, registered  # noqa: E402,F401
from clip_take import take_from_clip  # noqa: E402
POSITION_M = 1e-4


@pytest.fixture(scope="module")
def synthesized(bundle):
    """3 s of the dribble_forward preset with the default network: pose, ball, contacts, phases, labels."""
    take = synthesize(bundle, load_control_preset("dribble_forward"), 3.0).take
    assert take.ball is not None and take.contacts is not None and take.labels is not None
    return take


@pytest.fixture(scope="module")
def clip_take(library):
    return take_from_clip(load_clip(library / CLIP))


def world_heads(obj, names, frame: float) -> np.ndarray:
    scene = bpy.context.scene
    whole = int(np.floor(frame))
    scene.frame_set(whole, subframe=float(frame - whole))
    world = obj.matrix_world
    return np.array([world @ obj.pose.bones[n].head for n in names])


def fcurves(action) -> dict:
    return {(f.data_path, f.array_index): f for f in anim.channelbag(action).fcurves}


def keys_of(fcurve) -> tuple[np.ndarray, np.ndarray]:
    co = np.empty(2 * len(fcurve.keyframe_points), dtype=np.float32)
    fcurve.keyframe_points.foreach_get("co", co)
    return co[0::2].astype(np.float64), co[1::2].astype(np.float64)


def snapshot() -> dict:
    """What a failed bake must leave as it was."""
    def anim_state(obj):
        ad = obj.animation_data
        if ad is None:
            return None
        return (ad.action.name if ad.action else None,
                [(t.name, [(s.name, s.frame_start, s.frame_end) for s in t.strips]) for t in ad.nla_tracks])
    return {"actions": sorted((a.name, a.users) for a in bpy.data.actions),
            "objects": sorted(o.name for o in bpy.data.objects),
            "anim": {o.name: anim_state(o) for o in bpy.data.objects},
            "props": {o.name: sorted(o.keys()) for o in bpy.data.objects}}


# -- bake_take --------------------------------------------------------------------------------------------------

def test_synthesis_bakes_to_an_action_and_strip_that_play_the_take(armature, synthesized):
    scene = bpy.context.scene
    library_action = armature.animation_data.action
    take = synthesized
    result = bake.bake_take(scene, armature, take, frame_start=10)
    action, strip = result.action, result.strip
    assert action.name == f"{armature.name} {take.name}" == take_data.action_name(armature, take.name)
    assert strip.name == take.name and strip.action == action
    track = armature.animation_data.nla_tracks[take_data.TRACK]
    assert list(track.strips) == [strip]
    assert (strip.frame_start, strip.frame_end) == (10, 10 + take.frames - 1)
    # The NLA plays the bake: no active Action over it; the clip's Action is still kept by the library.
    assert armature.animation_data.action is None
    assert library_action.users >= 1
    assert action[take_data.TAKE_KEY] == take.name and action[take_data.FPS_KEY] == pytest.approx(take.fps)
    assert action.use_frame_range and tuple(action.frame_range) == (10, 10 + take.frames - 1)
    assert json.loads(action[take_data.JOINTS_KEY]) == list(take.skeleton.names)

    # The pose: world joint positions at several frames are the take's.
    _, positions = take.world()
    names = take.skeleton.names
    for f in (0, take.frames // 3, take.frames // 2, take.frames - 1):
        error = np.abs(world_heads(armature, names, 10 + f) - positions[f]).max()
        assert error < POSITION_M, (f, error)

    # Keys: every frame on every pose channel, a quaternion per bone, a location for the moving ones.
    curves = fcurves(action)
    pose = [k for k in curves if k[0].startswith("pose.bones")]
    quats = [k for k in pose if k[0].endswith("rotation_quaternion")]
    locs = [k for k in pose if k[0].endswith(".location")]
    assert len(quats) == 4 * len(names) and len(locs) % 3 == 0 and len(locs) >= 3
    assert all(len(curves[k].keyframe_points) == take.frames for k in pose)
    signals = take.signals()
    assert len(curves) == len(pose) + len(signals)
    assert result.fcurves == len(curves) + len(fcurves(result.ball_action))
    armature_keys = sum(len(f.keyframe_points) for f in curves.values())
    ball_keys = sum(len(f.keyframe_points) for f in fcurves(result.ball_action).values())
    assert armature_keys == take.frames * len(curves)
    assert ball_keys == take.frames * 5  # location x, y, z and the two hide switches
    assert result.keys == result.keys_before_reduction == armature_keys + ball_keys

    # Signals: custom properties with curves in the same Action, equal to the take's values.
    frames = 10 + np.arange(take.frames)
    for name, values in signals.items():
        prop = f"courtside_{name}"
        assert prop in armature.keys()
        fcurve = curves[(f'["{prop}"]', 0)]
        played = np.array([fcurve.evaluate(float(f)) for f in frames])
        np.testing.assert_allclose(played, values, atol=1e-6)
        interpolation = {k.interpolation for k in fcurve.keyframe_points}
        assert interpolation == ({'CONSTANT'} if name.startswith("contact_") else {'LINEAR'})
    # ... and the NLA plays them onto the armature's properties.
    frame = 10 + take.frames // 2
    scene.frame_set(frame)
    for name in ("contact_left_foot", "phase_left_foot_sin", "label_dribble"):
        assert armature[f"courtside_{name}"] == pytest.approx(float(signals[name][take.frames // 2]), abs=1e-6)

    # The ball: its own object, Action and strip; it moves like the take's ball.
    ball = take_data.ball_of(armature)
    assert ball is result.ball_object and ball.name == f"{armature.name} Ball"
    assert ball.animation_data.action is None
    ball_strip = ball.animation_data.nla_tracks[take_data.TRACK].strips[take.name]
    assert ball_strip.action == result.ball_action and ball_strip.frame_start == 10
    for f in (0, take.frames // 2, take.frames - 1):
        scene.frame_set(10 + f)
        np.testing.assert_allclose(np.array(ball.matrix_world.translation), take.ball[f], atol=1e-5)
        assert not ball.hide_viewport


def test_rebaking_replaces_never_duplicates(armature, synthesized):
    scene = bpy.context.scene
    first = bake.bake_take(scene, armature, synthesized, frame_start=1)
    pointer, count = first.action.as_pointer(), len(bpy.data.actions)
    objects = len(bpy.data.objects)
    again = bake.bake_take(scene, armature, synthesized)  # no start frame: stays where it was
    assert again.replaced and again.action.as_pointer() == pointer and again.frame_start == 1
    assert len(bpy.data.actions) == count and len(bpy.data.objects) == objects
    moved = bake.bake_take(scene, armature, synthesized, frame_start=200, reduce_error=1e-3)
    track = armature.animation_data.nla_tracks[take_data.TRACK]
    assert moved.action.as_pointer() == pointer and len(track.strips) == 1
    assert track.strips[0].frame_start == 200 and len(bpy.data.actions) == count
    assert not any(a.name.endswith(".001") for a in bpy.data.actions)
    assert len(take_data.ball_of(armature).animation_data.nla_tracks[take_data.TRACK].strips) == 1

    # Another take goes after the last strip; frames another strip holds are refused, nothing changed.
    short = synthesized.with_frames(slice(0, 30))
    short.name = "short"
    second = bake.bake_take(scene, armature, short)
    assert second.frame_start == 200 + synthesized.frames and len(track.strips) == 2
    before = snapshot()
    with pytest.raises(CourtsideError, match="taken by the strip"):
        bake.bake_take(scene, armature, short, frame_start=210)
    assert snapshot() == before
    assert [t.name for t in take_data.baked_takes(scene, armature)] == [synthesized.name, "short"]
    assert bake.remove_bake(armature, "short") and len(track.strips) == 1
    assert bpy.data.actions.get(take_data.action_name(armature, "short")) is None


def test_a_different_skeleton_is_a_clear_error_and_changes_nothing(armature, clip_take):
    scene = bpy.context.scene
    skeleton = clip_take.skeleton
    keep = [j for j, n in enumerate(skeleton.names) if n not in ("LThumb", "RThumb")]
    smaller = convert.new_armature(bpy.context, skeleton.subset(keep), "Small Rig")
    parents = skeleton.parents.copy()
    parents[skeleton.index("LeftArm")] = skeleton.index("Spine1")
    rewired = convert.new_armature(bpy.context, Skeleton(skeleton.names, parents, skeleton.offsets), "Rewired Rig")
    before = snapshot()
    with pytest.raises(CourtsideError, match=r"armature 'Small Rig' and clip '06_02' have different skeletons: "
                                             r"the armature lacks 2 of the clip's 31 bones \(LThumb, RThumb\)"):
        bake.bake_take(scene, smaller, clip_take)
    with pytest.raises(CourtsideError, match=r"have different skeletons: bone 'LeftArm' has the parent 'Spine1'"):
        bake.bake_take(scene, rewired, clip_take)
    assert snapshot() == before
    # The operator reports it (an ERROR report: bpy.ops raises), and changes nothing either.
    bpy.context.view_layer.objects.active = smaller
    with pytest.raises(RuntimeError, match="different skeletons"):
        bpy.ops.courtside.bake_clip()
    assert snapshot() == before


def test_reduced_keys_stay_within_the_error_as_blender_plays_them(armature, clip_take):
    scene = bpy.context.scene
    full = bake.bake_take(scene, armature, clip_take, frame_start=1)
    exact = {k: keys_of(f) for k, f in fcurves(full.action).items()}
    max_error = 1e-3
    reduced = bake.bake_take(scene, armature, clip_take, reduce_error=max_error)
    assert reduced.action == full.action and reduced.keys_before_reduction == full.keys
    assert reduced.keys < 0.7 * full.keys, (reduced.keys, full.keys)
    curves = fcurves(reduced.action)
    assert set(curves) == set(exact)
    worst = 0.0
    for key, fcurve in curves.items():
        frames, values = exact[key]
        played = np.array([fcurve.evaluate(float(f)) for f in frames])
        worst = max(worst, float(np.abs(played - values).max()))
        if key[0].endswith("rotation_quaternion"):  # one bone keeps one set of key frames
            assert np.array_equal(keys_of(fcurve)[0], keys_of(curves[(key[0], 0)])[0])
    assert worst <= max_error + 1e-6, worst
    print(f"\nreduced {full.keys} -> {reduced.keys} keys, worst channel error {worst:.2e} (bound {max_error})")


def test_take_from_armature_reads_the_bake_back(armature, synthesized):
    scene = bpy.context.scene
    take = synthesized.with_frames(slice(0, 60))
    take.name = "round trip"
    ball = take.ball.copy()
    ball[20:30] = np.nan  # the ball unknown for a while: hidden there, NaN when read back
    take.ball = ball
    result = bake.bake_take(scene, armature, take, frame_start=5)
    for f, hidden in ((4, False), (25, True), (40, False)):
        scene.frame_set(5 + f)
        assert result.ball_object.hide_viewport == hidden and result.ball_object.hide_render == hidden

    back = take_data.take_from_armature(scene, armature, result.strip)
    assert back.name == take.name and back.frames == take.frames and back.fps == take.fps
    assert back.skeleton.names == take.skeleton.names
    np.testing.assert_array_equal(back.skeleton.parents, take.skeleton.parents)
    assert np.abs(back.world()[1] - take.world()[1]).max() < 1e-5
    dots = np.abs((back.world()[0] * take.world()[0]).sum(axis=-1))
    assert dots.min() > 1 - 1e-6
    np.testing.assert_allclose(back.contacts, take.contacts, atol=1e-6)
    np.testing.assert_allclose(back.phases, take.phases, atol=1e-6)
    np.testing.assert_allclose(back.labels, take.labels, atol=1e-6)
    assert np.array_equal(np.isnan(back.ball).any(axis=1), np.isnan(ball).any(axis=1))
    known = ~np.isnan(ball).any(axis=1)
    np.testing.assert_allclose(back.ball[known], ball[known], atol=1e-6)
    # From the Action alone, and as the active Action (no strip): the same.
    from_action = take_data.take_from_armature(scene, armature, result.action)
    assert np.abs(from_action.world()[1] - take.world()[1]).max() < 1e-5
    # A reduced bake reads back within its error, and a rate-converted bake at its own key frames.
    timed = bake.bake_take(scene, armature, take, frame_step=4.0, reduce_error=1e-4)
    assert timed.frame_end == timed.frame_start + 4.0 * (take.frames - 1)
    back = take_data.take_from_armature(scene, armature, timed.strip)
    assert back.frames == take.frames and np.abs(back.world()[1] - take.world()[1]).max() < 2e-3


def test_an_imported_clips_action_reads_back_as_a_take(armature, clip_take):
    """Export of any imported clip: its Action (not baked by Courtside) read back from the armature."""
    scene = bpy.context.scene
    entry = scene.courtside.clips[0]
    back = take_data.take_from_armature(scene, armature, entry.action)
    assert back.frames == clip_take.frames and back.skeleton.names == clip_take.skeleton.names
    assert np.abs(back.world()[1] - clip_take.world()[1]).max() < POSITION_M
    takes = take_data.baked_takes(scene, armature)  # nothing baked: the active Action
    assert [t.name for t in takes] == [entry.action.name]


# -- the operators -----------------------------------------------------------------------------------------------

def test_bake_clip_operator_bakes_the_analysed_clip(armature, clip_take):
    scene = bpy.context.scene
    assert bpy.ops.courtside.analyze_clip() == {'FINISHED'}
    entry = scene.courtside.clips[0]
    assert bpy.ops.courtside.bake_clip() == {'FINISHED'}
    action = bpy.data.actions[take_data.action_name(armature, entry.name)]
    strip = armature.animation_data.nla_tracks[take_data.TRACK].strips[entry.name]
    assert strip.action == action and strip.frame_start == 1
    names = clip_take.skeleton.names
    _, positions = clip_take.world()
    for f in (0, 360, clip_take.frames - 1):
        assert np.abs(world_heads(armature, names, 1 + f) - positions[f]).max() < POSITION_M
    curves = fcurves(action)
    for prop in ("contact_left_foot", "phase_right_hand_cos", "label_dribble"):
        assert (f'["courtside_{prop}"]', 0) in curves
    # The analysis' contacts, the clip's segments as labels, its ball (hidden where unsolved).
    take = take_data.take_from_armature(scene, armature, strip)
    source = take_data.take_from_entry(bpy.context.scene, entry)
    np.testing.assert_allclose(take.contacts, source.contacts, atol=1e-6)
    np.testing.assert_allclose(take.labels, source.labels, atol=1e-6)
    assert take.ball is not None
    assert np.array_equal(np.isnan(take.ball).any(axis=1), np.isnan(source.ball).any(axis=1))
    # Again: replaced in place.
    count = len(bpy.data.actions)
    assert bpy.ops.courtside.bake_clip() == {'FINISHED'}
    assert len(bpy.data.actions) == count and len(armature.animation_data.nla_tracks[take_data.TRACK].strips) == 1


def test_bake_synthesis_operator_from_a_control_rig(armature):
    scene = bpy.context.scene
    rig = control_rig.new_control_rig(bpy.context)
    control_rig.key_preset(rig, load_control_preset("dribble_forward"), scene.frame_start, control_rig.scene_fps(scene))
    armature.courtside_live.rig = rig
    bpy.context.view_layer.objects.active = armature
    settings = scene.courtside_bake
    settings.seconds = 2.0
    settings.style_source = 'PRESET'
    settings.use_reduce, settings.reduce_error = True, 1e-3
    assert bpy.ops.courtside.bake_synthesis.poll()
    assert bpy.ops.courtside.bake_synthesis() == {'FINISHED'}
    strip = armature.animation_data.nla_tracks[take_data.TRACK].strips["dribble_forward"]
    step = control_rig.scene_fps(scene) / 30.0  # real time at the scene's 120 fps: a key every 4 frames
    assert strip.frame_start == scene.frame_start
    assert strip.frame_end == pytest.approx(scene.frame_start + 59 * step)
    assert scene.frame_end >= strip.frame_end
    take = take_data.take_from_armature(scene, armature, strip)
    assert take.frames == 60 and take.fps == 30.0 and take.contacts is not None
    hips = take.world()[1][:, take.skeleton.index("Hips")]
    assert hips[-1, 0] - hips[0, 0] > 0.2  # dribbling forward (+x), from a standstill
    # A seed instead of a preset; the same name again replaces.
    settings.style_source, settings.seed, settings.amplitude = 'SEED', 3, 0.5
    count = len(bpy.data.actions)
    assert bpy.ops.courtside.bake_synthesis() == {'FINISHED'}
    assert len(bpy.data.actions) == count


def test_bake_recording_operator(armature, bundle):
    scene = bpy.context.scene
    scene.frame_set(7)
    session = LiveSession(bundle, [armature], scene=scene).start()
    session.pressed.add("W")
    session.recording = True
    for _ in range(20):
        session.tick()
    session.stop()
    live_ops._state.update(session=None, last=session)
    try:
        scene.courtside_bake.real_time = False  # one key per tick, as performed
        assert bpy.ops.courtside.bake_recording() == {'FINISHED'}
        assert bpy.ops.courtside.bake_recording() == {'FINISHED'}  # a second take, after the first
    finally:
        live_ops._state.update(last=None)
    strips = take_data.baked_strips(armature)
    assert [s.name for s in strips] == ["live 1", "live 2"]
    assert strips[0].frame_start == 7 and strips[1].frame_start > strips[0].frame_end
    take = take_data.take_from_armature(scene, armature, strips[0])
    assert take.frames == 20 and take.ball is not None and take_data.ball_of(armature) is not None


def test_operators_are_undoable_and_poll(armature):
    """Undo itself needs a window (ed.undo's poll fails in background Blender), so the flags are checked."""
    for op in (bake_ops.COURTSIDE_OT_bake_synthesis, bake_ops.COURTSIDE_OT_bake_recording,
               bake_ops.COURTSIDE_OT_bake_clip, export_ops.COURTSIDE_OT_export_usd, export_ops.COURTSIDE_OT_export_exr):
        assert {'REGISTER', 'UNDO'} <= set(op.bl_options), op.bl_idname
    assert not bpy.ops.courtside.bake_synthesis.poll()  # no Control Rig
    live_ops._state.update(last=None, session=None)
    assert not bpy.ops.courtside.bake_recording.poll()
    assert bpy.ops.courtside.bake_clip.poll() and bpy.ops.courtside.export_usd.poll()
    bpy.context.view_layer.objects.active = None
    assert not bpy.ops.courtside.export_exr.poll()


EXPORT_SCRIPT = """
import json, sys
sys.path[:0] = [{pxr_site!r}, {repo!r}]
import bpy  # Blender's own pxr comes first on the path, as inside Blender
import numpy as np
import pxr
import addon
addon.register()
from pathlib import Path
from addon.blender.jobs import bake
from addon.core.library import load_clip
from addon.core.take import Take
from addon.exporters.exr_texture import read_bone_texture
from addon.exporters.usd_skel import read_usd_world_positions
folder = Path({folder!r})
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.courtside.import_clips(files=[{{"name": "06_02.bvh"}}], directory={library!r} + "/")
arm = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
bpy.context.view_layer.objects.active = arm
clip = load_clip({bvh!r})
take = Take("first", clip.skeleton, clip.rotations, clip.translations, clip.fps).with_frames(slice(0, 90))
bake.bake_take(bpy.context.scene, arm, take, frame_start=1)
out = {{"pxr": pxr.__file__}}
out["usd"] = list(bpy.ops.courtside.export_usd(filepath=str(folder / "takes.usda"), up_axis='Y'))
read = read_usd_world_positions(folder / "takes.usda")
out["usd_variants"] = sorted(read)
out["usd_error"] = float(np.abs(next(iter(read.values())) - take.world()[1]).max())
try:
    bpy.ops.courtside.export_usd(filepath=str(folder / "takes.usda"))
    out["exists"] = "no error"
except RuntimeError as error:
    out["exists"] = str(error)
out["usd_again"] = list(bpy.ops.courtside.export_usd(filepath=str(folder / "takes.usda"), overwrite=True))
out["scene"] = list(bpy.ops.courtside.export_usd(filepath=str(folder / "scene.usdc"), use_blender_exporter=True))
out["scene_size"] = (folder / "scene.usdc").stat().st_size
out["exr"] = list(bpy.ops.courtside.export_exr(filepath=str(folder / "bones.exr"), take="first"))
texture = read_bone_texture(folder / "bones.exr")
out["exr_error"] = float(np.abs(texture.positions - take.world()[1]).max())
out["leftovers"] = sorted(p.name for p in folder.iterdir() if p.name.startswith("."))
print("RESULT " + json.dumps(out))
from courtside.blender_session import leave; leave(0)  # bpy 4.2 / 4.5 cannot exit by themselves
"""


@pytest.mark.skipif(not (REPO_ROOT / "addon" / "exporters" / "usd_skel.py").is_file(), reason="no USD exporter")
def test_export_operators_in_blenders_own_process(tmp_path, library, cmu):
    """USD needs Blender's own pxr (never usd-core beside it), so the exports run in a fresh bpy process."""
    bpy_dir = Path(importlib.util.find_spec("bpy").origin).parent
    sites = sorted(bpy_dir.glob("*/python/lib/python3*/site-packages/pxr"))
    if not sites and (bpy_dir / "4.2").is_dir():
        pytest.skip("the bpy 4.2 wheel ships no pxr module (4.5 and 5.0 do)")
    assert sites, f"no pxr inside the bpy module at {bpy_dir}"
    script = EXPORT_SCRIPT.format(pxr_site=str(sites[0].parent), repo=str(REPO_ROOT), folder=str(tmp_path),
                                  library=str(library), bvh=str(cmu / CLIP))
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)  # hang guard
    lines = [line for line in run.stdout.splitlines() if line.startswith("RESULT ")]
    assert lines, run.stderr[-3000:] + run.stdout[-2000:]
    out = json.loads(lines[-1][len("RESULT "):])
    assert out["pxr"].startswith(str(bpy_dir))
    assert out["usd"] == ["FINISHED"] and out["usd_again"] == ["FINISHED"]
    assert len(out["usd_variants"]) == 1 and out["usd_error"] < POSITION_M
    assert "exists" in out["exists"]
    assert out["scene"] == ["FINISHED"] and out["scene_size"] > 1000
    assert out["exr"] == ["FINISHED"] and out["exr_error"] < POSITION_M
    assert out["leftovers"] == []
