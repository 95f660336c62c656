"""A live session on armatures of other skeletons, driven through the bone map: Mixamo- and
Unreal-named rigs (A-pose arms, rolled bones, other chain counts, longer legs) walk forward on the
keyboard, and every bone points where the offline retarget (`core.retarget`, no IK) of the same
recorded controller poses puts it."""
from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from addon.blender.jobs import bake, live as live_session  # noqa: E402
from addon.blender.jobs.live import Character, LiveSession  # noqa: E402
from addon.blender.jobs.retarget import target_skeleton  # noqa: E402
from addon.core.errors import CourtsideError  # noqa: E402
from addon.core.retarget import retarget  # noqa: E402
from addon.core.retarget_map import auto_map  # noqa: E402
from addon.core.skeleton import Skeleton  # noqa: E402

from blender_fixtures import bundle, registered  # noqa: E402,F401
from retarget_rigs import mixamo_rig, unreal_rig  # noqa: E402
from test_retarget_blender import _armature_from  # noqa: E402

pytestmark = pytest.mark.blender

TICKS = 30
LIMBS = ("upper_arm", "forearm", "upper_leg", "lower_leg", "foot")
HIPS = {"mixamo": "mixamorig:Hips", "unreal": "pelvis"}


def world_heads(obj, names):
    bpy.context.view_layer.update()
    return np.array([tuple(obj.matrix_world @ obj.pose.bones[n].head) for n in names])


def limb_pairs(bone_map):
    """(bone, the joint its bone points at) for the mapped limbs of both sides."""
    pairs = []
    for side in ("left", "right"):
        chain = [bone_map.bones(f"{side}_{p}")[0] for p in LIMBS + ("toe",)]
        arm = [bone_map.bones(f"{side}_{p}")[0] for p in ("upper_arm", "forearm", "hand")]
        pairs += list(zip(arm, arm[1:])) + list(zip(chain[2:], chain[3:]))
    return pairs


def ancestry(skeleton, joint):
    """The joint and every joint above it."""
    out = [joint]
    while skeleton.parents[out[-1]] >= 0:
        out.append(int(skeleton.parents[out[-1]]))
    return out


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.mark.parametrize("rig", ["mixamo", "unreal"])
def test_live_session_drives_a_rig_of_another_skeleton(bundle, rig):
    target = _armature_from({"mixamo": mixamo_rig, "unreal": unreal_rig}[rig](), f"Live {rig}")
    skeleton = target_skeleton(target)
    bone_map = auto_map(skeleton)
    names = skeleton.names
    session = LiveSession(bundle, [Character(target, bone_map=bone_map)]).start()
    start = world_heads(target, [HIPS[rig]])[0]
    session.pressed.add("W")
    session.recording = True
    for _ in range(TICKS):
        session.tick(live_session.STEP_S)
    heads = world_heads(target, names)
    assert np.isfinite(heads).all()
    assert heads[names.index(HIPS[rig])][0] - start[0] > 0.5  # 1 s of W: forward (+x)
    ball = np.array(bpy.data.objects[f"{target.name} Live Ball"].location)
    assert np.isfinite(ball).all() and ball[2] > 0.0
    print(f"\nlive onto {rig} ({len(names)} bones): {session.describe_timing()}")

    # The offline retarget of the recorded controller poses, without the contact IK.
    take = bake.take_from_recording(session, 0, "live")
    expected = retarget(take, skeleton, bone_map, foot_ik=False, hand_ik=False).take.world()[1][-1]
    pairs = [(names.index(a), names.index(b)) for a, b in limb_pairs(bone_map)]
    live_dirs = unit(np.array([heads[b] - heads[a] for a, b in pairs]))
    offline_dirs = unit(np.array([expected[b] - expected[a] for a, b in pairs]))
    np.testing.assert_allclose(live_dirs, offline_dirs, atol=1e-4)
    # The whole body about its hips (the scaling origin is the first live pose, the take's is its first
    # frame: with a leg ratio other than 1 the paths differ by a constant, and a still root bone with them).
    hips = names.index(HIPS[rig])
    body = [j for j in range(len(names)) if hips in ancestry(skeleton, j)]
    np.testing.assert_allclose(heads[body] - heads[hips], expected[body] - expected[hips], atol=1e-4)
    session.stop()


def test_an_armature_without_the_networks_skeleton_or_a_bone_map_is_refused(bundle):
    torso = Skeleton(["Hips", "Spine", "Head", "LeftArm", "LeftForeArm", "LeftHand"], [-1, 0, 1, 1, 3, 4],
                     [[0, 0, 1], [0, 0, 0.3], [0, 0, 0.3], [0.2, 0, 0], [0, 0, -0.3], [0, 0, -0.25]])
    target = _armature_from(torso, "Torso")
    with pytest.raises(CourtsideError, match="does not match the network's skeleton.*lacks.*left_upper_leg"):
        LiveSession(bundle, [target]).start()
    assert target.animation_data is None


def test_start_live_hands_the_retarget_panels_rows_to_the_session():
    from addon.blender.ops import live_ops
    from addon.blender.ops.retarget_ops import bone_map_of, set_rows

    target = _armature_from(mixamo_rig(), "Live rows")
    for obj in bpy.context.scene.objects:
        obj.select_set(obj == target)
    bpy.context.view_layer.objects.active = target
    (plain,) = live_ops.characters_from_context(bpy.context)
    assert plain.bone_map is None  # no rows: the session maps the bone names itself
    edited = auto_map(target_skeleton(target))
    set_rows(target, edited)
    (character,) = live_ops.characters_from_context(bpy.context)
    assert character.bone_map is not None and character.bone_map.chains == bone_map_of(target).chains


def test_a_retargeted_live_recording_bakes_onto_the_users_armature(bundle):
    target = _armature_from(mixamo_rig(), "Live bake")
    session = LiveSession(bundle, [Character(target)]).start()
    assert session.retargeted_map(0) is not None
    session.pressed.add("W")
    session.recording = True
    for _ in range(TICKS):
        session.tick(live_session.STEP_S)
    session.stop()
    from addon.blender.ops import live_ops
    live_ops._state.update(session=None, last=session, stop=False)  # as the modal operator leaves it
    assert bpy.ops.courtside.bake_recording() == {'FINISHED'}
    strips = target.animation_data.nla_tracks["Courtside"].strips
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    seconds = (strips[0].frame_end - strips[0].frame_start + 1) / fps  # the strip plays at the scene's rate
    assert len(strips) == 1 and seconds >= (TICKS - 1) / 30.0
    assert strips[0].action.name.startswith(target.name)  # on the user's armature, not the network's
