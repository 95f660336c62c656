"""Live synthesis in Blender: LiveSession on CMU armatures with the default network, the Control Rig,
recording to an Action, restoring on stop, and the modal operator driven with fake events
(background Blender runs no modal handlers or timers)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

import bpy  # noqa: E402

from addon.blender.data import anim, control_rig  # noqa: E402
from addon.blender.jobs import bake, live as live_session  # noqa: E402
from addon.blender.jobs.live import Character, LiveSession  # noqa: E402
from addon.core.runtime.settings import ControllerSettings  # noqa: E402
from addon.blender.ops import live_ops  # noqa: E402
from addon.blender.ui import live_props  # noqa: E402
from addon.core.errors import CourtsideError  # noqa: E402
from addon.core.frame_clock import FrameClock  # noqa: E402

pytestmark = pytest.mark.blender

from blender_fixtures import armature, bundle, library, registered  # noqa: E402,F401


def pose_arrays(obj):
    bones = obj.pose.bones
    q = np.empty(len(bones) * 4, dtype=np.float32)
    t = np.empty(len(bones) * 3, dtype=np.float32)
    bones.foreach_get("rotation_quaternion", q)
    bones.foreach_get("location", t)
    return q.reshape(-1, 4), t.reshape(-1, 3)


def hips_world(obj):
    bpy.context.view_layer.update()
    return np.array((obj.matrix_world @ obj.pose.bones["Hips"].matrix).translation)


def test_keyboard_w_walks_forward_records_and_stop_restores(armature, bundle):
    scene = bpy.context.scene
    scene.frame_set(5)
    action = armature.animation_data.action
    q0, t0 = pose_arrays(armature)
    session = LiveSession(bundle, [armature], scene=scene).start()
    assert armature.animation_data.action is None  # the live pose is not overwritten by the clip
    start_hips = hips_world(armature)
    session.pressed.add("W")
    session.recording = True
    for _ in range(60):
        session.tick(live_session.STEP_S)
    q1, t1 = pose_arrays(armature)
    assert np.isfinite(q1).all() and np.isfinite(t1).all()
    assert np.abs(q1 - q0).max() > 0.05  # the pose changed
    end_hips = hips_world(armature)
    assert end_hips[0] - start_hips[0] > 1.0, (start_hips, end_hips)  # 2 s of W: forward (+x) over 1 m
    assert abs(end_hips[1] - start_hips[1]) < 0.5
    ball = bpy.data.objects[f"{armature.name} Live Ball"]
    assert np.isfinite(np.array(ball.location)).all() and ball.location.z > 0.0
    ms = session.mean_ms()
    assert all(v >= 0 for v in ms) and sum(ms) > 0
    print(f"\nlive, 1 character: {session.describe_timing()}")
    assert len(session.recordings[0]) == 60

    session.stop()
    assert armature.animation_data.action == action
    q2, t2 = pose_arrays(armature)
    np.testing.assert_allclose(q2, q0, atol=1e-6)
    np.testing.assert_allclose(t2, t0, atol=1e-6)
    assert scene.frame_current == 5

    take = bake.take_from_recording(session, 0, "live test")
    assert take.frames == 60 and take.contacts.shape == (60, 5) and take.phases.shape == (60, 5, 2)
    result = bake.bake_take(scene, armature, take, frame_start=5)
    fcurves = list(anim.channelbag(result.action, create=True).fcurves)
    hips = [f for f in fcurves if f.data_path == 'pose.bones["Hips"].location']
    assert len(hips) == 3
    for fcurve in hips:
        frames = np.empty(2 * len(fcurve.keyframe_points), dtype=np.float32)
        fcurve.keyframe_points.foreach_get("co", frames)
        np.testing.assert_array_equal(frames[0::2], np.arange(5, 65))
    # The baked strip plays the recorded motion: its last frame has the hips where the session left them.
    scene.frame_set(64)
    np.testing.assert_allclose(hips_world(armature), end_hips, atol=1e-3)


def test_two_armatures_share_one_batched_controller(armature, bundle):
    second = armature.copy()
    second.data = armature.data  # same skeleton
    bpy.context.scene.collection.objects.link(second)
    session = LiveSession(bundle, [armature, Character(second, style="lively")]).start()
    assert session.controller.n == 2
    session.pressed.add("W")
    for _ in range(30):
        results = session.tick()
    assert len(results) == 2
    a, b = hips_world(armature), hips_world(second)
    assert np.linalg.norm(a[:2] - b[:2]) > 0.5  # placed apart, not on top of each other
    qa, qb = pose_arrays(armature)[0], pose_arrays(second)[0]
    assert np.isfinite(qa).all() and np.isfinite(qb).all()
    assert bpy.data.objects.get(f"{second.name} Live Ball") is not None
    print(f"\nlive, 2 characters: {session.describe_timing()}")
    session.stop()


def test_two_armatures_share_one_ball_and_a_steal_moves_it(armature, bundle):
    second = armature.copy()
    second.data = armature.data
    second.location = (0.0, -0.8, 0.0)  # beside the first, on its dribbling (right) hand's side
    bpy.context.scene.collection.objects.link(second)
    bpy.context.view_layer.update()
    session = LiveSession(bundle, [armature, second], shared_ball=True).start()
    assert session.shared_ball and session.controller.shared_ball and session.owner() == 0
    roots = session.controller.state.root_pos
    assert np.linalg.norm(roots[1, :2] - roots[0, :2]) == pytest.approx(0.8, abs=0.05)
    ball = bpy.data.objects[live_session.SHARED_BALL]
    assert [b for b in session.balls if b is not None] == [ball]
    assert bpy.data.objects.get(f"{second.name} Live Ball") is None
    session.recording = True
    for _ in range(10):
        session.tick()
    assert session.owner() == 0
    session.pressed.add("F")  # both characters on the keyboard steal; only the defender can
    for ticks in range(1, 46):
        results = session.tick()
        if session.owner() == 1:
            break
    session.pressed.discard("F")
    assert session.owner() == 1, "the second character never stole the ball"
    print(f"\nlive steal: the ball changed hands after {ticks} ticks")
    assert results[1].has_ball and not results[0].has_ball
    np.testing.assert_allclose(np.array(ball.location), results[0].ball, atol=1e-5)
    session.tick()
    assert f"ball: {second.name}" in session.status
    assert np.isfinite(np.stack(session.recordings[0].balls)).all()  # the one ball goes with the first take
    assert np.isnan(np.stack(session.recordings[1].balls)).all()
    session.stop()


def _rig_run(armature, bundle, rig, ticks=45):
    session = LiveSession(bundle, [Character(armature, source=live_session.RIG, rig=rig)]).start()
    for _ in range(ticks):
        session.tick()
    q, t = pose_arrays(armature)
    hips = hips_world(armature)
    session.stop()
    return q, t, hips


def test_control_rig_from_a_preset_drives_the_character_deterministically(armature, bundle):
    bpy.context.view_layer.objects.active = None
    assert bpy.ops.courtside.add_control_rig() == {'FINISHED'}
    rig = bpy.data.objects[control_rig.RIG_NAME]
    assert set(control_rig.control_curves.CHANNELS) <= set(rig.keys())
    assert rig.id_properties_ui("move_x").as_dict()["min"] == -1.0
    bpy.context.view_layer.objects.active = rig
    assert bpy.ops.courtside.load_control_preset(preset="dribble_forward") == {'FINISHED'}
    scene = bpy.context.scene
    fps = control_rig.scene_fps(scene)
    # Sampled from the F-curves: 0 before 1 s, 0.8 from 1.5 s.
    assert control_rig.sample_rig(rig, scene.frame_start).move_x == pytest.approx(0.0)
    assert control_rig.sample_rig(rig, scene.frame_start + 2.0 * fps).move_x == pytest.approx(0.8)
    scene.frame_set(scene.frame_start + int(2 * fps))
    start = hips_world(armature)
    # Start at 1.5 s: the rig says walk forward.
    run1 = _rig_run(armature, bundle, rig)
    run2 = _rig_run(armature, bundle, rig)
    np.testing.assert_allclose(run1[0], run2[0], atol=1e-6)
    np.testing.assert_allclose(run1[2], run2[2], atol=1e-6)
    assert run1[2][0] - start[0] > 0.5


def test_another_skeleton_is_a_clear_error(bundle):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    data = bpy.data.armatures.new("Other")
    obj = bpy.data.objects.new("Other", data)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    bone = data.edit_bones.new("root")
    bone.tail = (0, 0, 1)
    bpy.ops.object.mode_set(mode='OBJECT')
    with pytest.raises(CourtsideError, match="does not match the network's skeleton"):
        LiveSession(bundle, [obj]).start()


def test_gamepad_without_a_pad_is_neutral_with_a_status(armature, bundle):
    session = LiveSession(bundle, [Character(armature, source=live_session.GAMEPAD, gamepad_slot=0)]).start()
    start = hips_world(armature)
    for _ in range(20):
        session.tick()
    assert "no gamepad in slot 1" in session.status
    assert np.linalg.norm(hips_world(armature)[:2] - start[:2]) < 0.3  # neutral: standing
    session.stop()


class _ModalOperator:
    """The operator's modal methods on a plain object, with a synthetic clock (`now` is advanced
    by the test) in place of the real one, so the steps owed per timer event are exact."""
    modal = live_ops.COURTSIDE_OT_live_start.modal
    _finish = live_ops.COURTSIDE_OT_live_start._finish

    def __init__(self, session):
        self._session, self._timer, self.reports = session, None, []
        self.now = 0.0
        self._clock = FrameClock(live_session.STEP_S)
        self._clock.start(self.now)

    def _now(self):
        return self.now

    def report(self, kind, message):
        self.reports.append((sorted(kind)[0], message))


class _Event:
    def __init__(self, type, value='NOTHING', shift=False):
        self.type, self.value, self.shift = type, value, shift


def test_modal_operator_with_fake_events(armature):
    context = bpy.context
    for obj in context.scene.objects:
        obj.select_set(obj == armature)
    context.view_layer.objects.active = armature
    assert live_ops.COURTSIDE_OT_live_start.poll(context)
    action = armature.animation_data.action
    status = context.window_manager.courtside_live
    assert status.root_follow == pytest.approx(ControllerSettings.root_follow)  # the panel's Follow Stick
    status.root_follow = 0.25
    session = live_ops.start_session(context)  # loads the default network into the scene
    assert context.scene.courtside.network.is_default
    assert session.controller.settings.root_follow == pytest.approx(0.25)
    status.root_follow = ControllerSettings.root_follow
    operator = _ModalOperator(session)
    assert operator.modal(context, _Event('W', 'PRESS')) == {'RUNNING_MODAL'}  # consumed
    assert "W" in session.pressed
    assert operator.modal(context, _Event('MOUSEMOVE')) == {'PASS_THROUGH'}
    assert operator.modal(context, _Event('K', 'PRESS')) == {'PASS_THROUGH'}  # not a live key
    assert operator.modal(context, _Event('R', 'PRESS', shift=True)) == {'RUNNING_MODAL'}
    assert session.recording
    for _ in range(10):  # a timer on time: one step per event
        operator.now += live_session.STEP_S
        assert operator.modal(context, _Event('TIMER')) == {'PASS_THROUGH'}
    assert session.ticks == 10 and len(session.recordings[0]) == 10
    for _ in range(4):  # Blender lagging, a timer event every 0.1 s: 3 steps each, real time kept
        operator.now += 0.1
        assert operator.modal(context, _Event('TIMER')) == {'PASS_THROUGH'}
    assert session.ticks == 22 and len(session.recordings[0]) == 22
    assert operator.modal(context, _Event('TIMER')) == {'PASS_THROUGH'}  # no time passed: no step
    assert session.ticks == 22
    assert context.window_manager.courtside_live.ms_total > 0
    assert operator.modal(context, _Event('W', 'RELEASE')) == {'RUNNING_MODAL'}
    assert "W" not in session.pressed
    assert operator.modal(context, _Event('ESC', 'PRESS')) == {'CANCELLED'}
    assert not session.running and live_ops.active_session() is None
    assert armature.animation_data.action == action
    assert operator.reports and "stopped after 22 steps" in operator.reports[-1][1]
    # The recording bakes through the UNDO-able operator, as a strip of the Courtside NLA track.
    assert bpy.ops.courtside.bake_recording() == {'FINISHED'}
    strips = armature.animation_data.nla_tracks["Courtside"].strips
    assert len(strips) == 1 and strips[0].frame_end - strips[0].frame_start + 1 >= 22


def test_save_style_preset_is_listed(tmp_path, armature):
    assert bpy.ops.courtside.save_style_preset(name="mine", seed=11, amplitude=0.3,
                                               folder=str(tmp_path)) == {'FINISHED'}
    data = json.loads((tmp_path / "mine.json").read_text())
    assert data["seed"] == 11 and data["amplitude"] == pytest.approx(0.3)
    names = [item[0] for item in live_props.style_items(None, bpy.context)]
    assert names[0] == "steady" and "lively" in names
