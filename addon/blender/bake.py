"""Baking a Take (synthesis, live recording, imported clip) to Actions and NLA strips, and reading it back.

`bake_take(scene, armature, take)` writes one Action per take and armature, "<armature> <take>":
 - the pose: `core.bonespace.pose_basis` against the armature's rest, one quaternion F-curve group per
   bone and a location group for the bones that move (the root always), keys written in bulk with
   `anim.write_keys` (foreach_set), optionally reduced with `core.keyreduce` under a maximum error;
 - the signals: every `take.signals()` entry as the custom property `courtside_<signal>` of the
   armature with its F-curve in the same Action (contacts stepped, phases and labels linear);
 - the ball: keyed on the armature's ball sphere ("<armature> Ball", remembered as
   `armature["courtside_ball"]`) in its own Action "<armature> <take> Ball", hidden (keyed
   hide_viewport / hide_render) where the take does not know it.
Each Action gets a strip, named like the take, in a "Courtside" NLA track of its object, starting at
the bake's first frame (Action frames are scene frames: the strip maps them one to one). The armature's
and the ball's active Actions are cleared so the NLA plays what was baked; the Action an armature
played before is kept (a fake user when nothing else uses it).

Baking the same take name onto the same armature again replaces: the same Actions are emptied and
keyed again and their strips are made again at the same place (or the new start), so neither
`bpy.data.actions` nor the track gains a duplicate. Everything is checked and computed before the
first change, so an error (another skeleton, frames taken by another strip) leaves the file as it was.

`take_from_armature` reads a baked take (or any Action with quaternion bone channels, such as an
imported clip's) back into a Take; `baked_takes` gives every strip of the Courtside track. The
exporters (USD, EXR) consume those.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass

import bpy
import numpy as np

from ..core import keyreduce, quat
from ..core.bonespace import pose_basis
from ..core.contacts import CONTACT_BONES
from ..core.errors import CourtsideError
from ..core.labels import LABELS
from ..core.skeleton import Skeleton, local_from_world
from ..core.take import Take
from . import anim, ball_object
from .convert import MOVING_BONE_M, _matrices, _object_transform, bone_order, nearest_parents, rest_pose
from .curves import GROUP as SIGNAL_GROUP
from .curves import PREFIX, ensure_property, write_step_keys
from .live_session import STEP_S

TRACK = "Courtside"
TAKE_KEY = "courtside_take"  # on a baked Action: the take's name
FPS_KEY = "courtside_fps"
STEP_KEY = "courtside_frame_step"  # scene frames per take frame
FRAMES_KEY = "courtside_frames"  # the take's frame count
JOINTS_KEY = "courtside_joints"  # JSON list of the take's joints, in its order
KIND_KEY = "courtside_bake"  # "pose" or "ball"
BALL_KEY = "courtside_ball"  # on the armature: its ball object
OWNER_KEY = "courtside_armature"  # on a ball object: the armature it belongs to
BALL_GROUP = "Ball"
_HIDE_PATHS = ("hide_viewport", "hide_render")
_INTERP = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items
_LINEAR, _CONSTANT = _INTERP["LINEAR"].value, _INTERP["CONSTANT"].value


@dataclass
class BakeResult:
    action: object
    strip: object
    ball_object: object | None
    ball_action: object | None
    keys: int  # keys written (pose, signals and ball)
    keys_before_reduction: int  # what an unreduced bake writes
    frame_start: int
    frame_end: float  # the scene frame of the take's last frame
    replaced: bool  # an earlier bake of this take was replaced
    seconds: float
    fcurves: int = 0  # F-curves written (pose, signals and ball)
    ball_strip: object | None = None


# -- names and lookups ---------------------------------------------------------------------------------------

def action_name(armature, take_name: str) -> str:
    return f"{armature.name} {take_name}"


def bone_path(bone: str) -> str:
    return f'pose.bones["{bpy.utils.escape_identifier(bone)}"]'


def courtside_track(obj, create: bool = False):
    anim_data = obj.animation_data
    if anim_data is None:
        if not create:
            return None
        anim_data = obj.animation_data_create()
    track = anim_data.nla_tracks.get(TRACK)
    if track is None and create:
        track = anim_data.nla_tracks.new()
        track.name = TRACK
    return track


def _strip_of_take(track, take_name: str):
    if track is None:
        return None
    for strip in track.strips:
        if strip.action is not None and strip.action.get(TAKE_KEY) == take_name:
            return strip
    return None


def _baked_action(name: str, take_name: str, kind: str):
    """An existing Action of ours with this name and take (for re-baking a take whose strip was deleted)."""
    action = bpy.data.actions.get(name)
    if action is not None and action.get(TAKE_KEY) == take_name and action.get(KIND_KEY) == kind:
        return action
    return None


def ball_of(armature):
    """The armature's ball object (`armature["courtside_ball"]`), or None when it has none (or it was deleted)."""
    obj = armature.get(BALL_KEY)
    if isinstance(obj, bpy.types.Object) and obj.name in bpy.data.objects:
        return obj
    return None


def channelbag(action, create: bool = False):
    """The container of the object slot's F-curves in `action` (the Action itself before 4.4), or None."""
    if not anim.is_layered(action):
        return action
    slot = anim.action_slot_for(action)
    if slot is None:
        if not create:
            return None
        slot = action.slots.new('OBJECT', "Slot")
    if not action.layers:
        if not create:
            return None
        action.layers.new("Layer")
    layer = action.layers[0]
    if not layer.strips:
        if not create:
            return None
        layer.strips.new(type='KEYFRAME')
    return layer.strips[0].channelbag(slot, ensure=create)


# -- the skeleton check ------------------------------------------------------------------------------------------

def check_skeleton(armature, take: Take) -> None:
    """A CourtsideError unless the armature has every joint of the take with the same parents (its
    nearest ancestor among the take's joints). Extra bones (helpers, twist bones) are allowed: they
    stay in their rest pose."""
    if armature is None or getattr(armature, "type", None) != 'ARMATURE':
        raise CourtsideError(f"'{getattr(armature, 'name', armature)}' is not an armature")
    problem = skeleton_difference(armature, take.skeleton)
    if problem:
        raise CourtsideError(f"armature '{armature.name}' and clip '{take.name}' have different skeletons: {problem}")


def skeleton_difference(armature, skeleton: Skeleton) -> str | None:
    """What differs between the armature's bones and the skeleton's joints (None: they match)."""
    bones = armature.data.bones
    names = skeleton.names
    missing = [n for n in names if bones.get(n) is None]
    if missing:
        shown = ", ".join(missing[:4]) + (", ..." if len(missing) > 4 else "")
        return f"the armature lacks {len(missing)} of the clip's {len(names)} bones ({shown})"
    for n, p, q in zip(names, skeleton.parents, nearest_parents(bones, names)):
        expected = names[p] if p >= 0 else None
        found = names[q] if q >= 0 else None
        if found != expected:
            return (f"bone '{n}' has the parent {repr(found) if found else 'none'} on the armature, "
                    f"{repr(expected) if expected else 'none'} in the clip")
    return None


# -- computing the keys (no Blender data changed) ------------------------------------------------------------

@dataclass
class _Curve:
    data_path: str
    index: int
    group: str
    frames: np.ndarray  # float32 scene frames
    values: np.ndarray  # float32
    constant: bool = False


def _group_keys(frames, groups, reduce_error, stepped=False):
    """Per group, the indices to key (all of them without reduction)."""
    n = len(frames)
    if reduce_error is None:
        return [np.arange(n) for _ in groups]
    if stepped:
        return [keyreduce.reduce_steps(g, reduce_error) for g in groups]
    return keyreduce.reduce_groups(frames, groups, reduce_error)


def _pose_curves(armature, take: Take, frames: np.ndarray, reduce_error) -> tuple[list[_Curve], int]:
    names = take.skeleton.names
    rest_rot, rest_head = rest_pose(armature, names)
    rotations, locations = pose_basis(take.skeleton.parents, take.rotations, take.translations, rest_rot,
                                      rest_head, _object_transform(armature))
    moving = (np.abs(locations).max(axis=0).max(axis=-1) > MOVING_BONE_M) | (take.skeleton.parents < 0)
    groups, specs = [], []
    for j, bone in enumerate(names):
        path = bone_path(bone)
        if moving[j]:
            groups.append(locations[:, j])
            specs.append((f"{path}.location", bone))
        groups.append(rotations[:, j])
        specs.append((f"{path}.rotation_quaternion", bone))
    kept = _group_keys(frames, groups, reduce_error)
    curves, unreduced = [], 0
    for (path, bone), values, keep in zip(specs, groups, kept):
        unreduced += values.size
        for c in range(values.shape[1]):
            curves.append(_Curve(path, c, bone, frames[keep], values[keep, c].astype(np.float32)))
    return curves, unreduced


def _signal_kind(signal: str) -> tuple[bool, tuple[float, float] | None, str]:
    """(stepped, limits, description) of a take signal."""
    if signal.startswith("contact_"):
        bone = signal[len("contact_"):]
        return True, (0.0, 1.0), f"Courtside: {bone.replace('_', ' ')} in contact (1) or not (0)"
    if signal.startswith("label_"):
        label = signal[len("label_"):]
        return False, (0.0, 1.0), f"Courtside: action label '{label}' (0..1)"
    if signal.startswith("phase_"):
        return False, None, f"Courtside: local phase {signal[len('phase_'):].replace('_', ' ')}"
    return False, None, f"Courtside: {signal}"


def _signal_curves(take: Take, frames: np.ndarray, reduce_error) -> tuple[list[_Curve], int]:
    signals = take.signals()
    stepped = {s: _signal_kind(s)[0] for s in signals}
    linear = [s for s in signals if not stepped[s]]
    steps = [s for s in signals if stepped[s]]
    keep = dict(zip(linear, _group_keys(frames, [signals[s] for s in linear], reduce_error)))
    keep.update(zip(steps, _group_keys(frames, [signals[s] for s in steps], reduce_error, stepped=True)))
    curves = [_Curve(f'["{PREFIX}{s}"]', 0, SIGNAL_GROUP, frames[keep[s]], signals[s][keep[s]].astype(np.float32),
                     constant=stepped[s]) for s in signals]
    return curves, sum(len(v) for v in signals.values())


def _ball_curves(take: Take, frames: np.ndarray, reduce_error) -> tuple[list[_Curve], int]:
    ball = take.ball
    known = np.isfinite(ball).all(axis=1)
    curves = []
    known_frames = frames[known]
    positions = ball[known]
    keep = _group_keys(known_frames, [positions], reduce_error)[0]
    for c in range(3):
        curves.append(_Curve("location", c, BALL_GROUP, known_frames[keep], positions[keep, c].astype(np.float32)))
    hidden = (~known).astype(np.float32)
    steps = keyreduce.reduce_steps(hidden, 0.0) if reduce_error is not None else np.arange(len(frames))
    for path in _HIDE_PATHS:  # keyed even when always shown: another take's strip may hide the ball
        curves.append(_Curve(path, 0, BALL_GROUP, frames[steps], hidden[steps], constant=True))
    return curves, 3 * int(known.sum()) + 2 * len(frames)


# -- writing ---------------------------------------------------------------------------------------------------

def _write_curves(container, curves: list[_Curve]) -> int:
    keys = 0
    for curve in curves:
        fcurve = anim.new_fcurve(container, curve.data_path, curve.index, curve.group)
        if curve.constant:
            write_step_keys(fcurve, curve.frames, curve.values)
        else:
            anim.write_keys(fcurve, curve.frames, curve.values)
        keys += len(curve.frames)
    return keys


def _emptied_action(existing, name: str):
    """(action, container): `existing` with its F-curves removed, else a new Action."""
    if existing is None:
        return anim.new_action(name)
    container = channelbag(existing, create=True)
    container.fcurves.clear()
    for group in list(getattr(container, "groups", ())):  # emptied groups would pile up in the Graph Editor
        try:
            container.groups.remove(group)
        except (AttributeError, RuntimeError, TypeError):
            break
    if existing.name != name:
        existing.name = name
    return existing, container


def _mark_timing(action, frame_step: float, frames: int) -> None:
    action[STEP_KEY] = frame_step
    action[FRAMES_KEY] = int(frames)


def _set_range(action, start: float, end: float) -> None:
    action.use_frame_range = True
    # Blender keeps start <= end on each assignment: widen first, then set.
    action.frame_end = max(end, action.frame_end)
    action.frame_start = start
    action.frame_end = end


def _keep_active_action(anim_data) -> None:
    """Clear the active Action so the NLA plays; an Action nothing else uses gets a fake user (kept on save)."""
    action = anim_data.action
    if action is None:
        return
    if action.users <= 1 and not action.use_fake_user:
        action.use_fake_user = True
    anim_data.action = None


_STRIP_SETTINGS = ("blend_type", "extrapolation", "mute", "influence", "use_animated_influence", "use_reverse")


def _place_strip(obj, track, old_strip, name: str, start: int, action):
    """A strip for `action` at `start` in `track`, replacing `old_strip` (its blend settings kept)."""
    settings = {k: getattr(old_strip, k) for k in _STRIP_SETTINGS} if old_strip is not None else {}
    if old_strip is not None:
        track.strips.remove(old_strip)
    strip = track.strips.new(name, start, action)
    strip.name = name
    if hasattr(strip, "action_slot") and strip.action_slot is None:
        slot = anim.action_slot_for(action)
        if slot is not None:
            strip.action_slot = slot
    for key, value in settings.items():
        try:
            setattr(strip, key, value)
        except (AttributeError, TypeError, RuntimeError):
            pass
    _keep_active_action(obj.animation_data)
    return strip


def _taken_by(track, skip, start: int, end: int):
    """The first strip of `track` (other than `skip`) that overlaps frames start..end, or None."""
    if track is None:
        return None
    for strip in track.strips:
        if skip is not None and strip == skip:
            continue
        if strip.frame_start <= end and strip.frame_end >= start:
            return strip
    return None


def _next_free_frame(track, skip) -> int | None:
    ends = [s.frame_end for s in (track.strips if track is not None else []) if skip is None or s != skip]
    return int(np.floor(max(ends))) + 1 if ends else None


def bake_take(scene, armature, take: Take, *, frame_start: int | None = None, reduce_error: float | None = None,
              ball: bool = True, name: str | None = None, frame_step: float = 1.0) -> BakeResult:
    """Bake `take` onto `armature` as an Action and a strip of its "Courtside" NLA track; see the module
    docstring. frame_start: the scene frame of the take's first frame; None: where this take's strip
    already is when re-baking, else after the track's last strip, else the scene's start frame.
    reduce_error: None keys every frame; a number reduces each channel group (a bone's quaternion, its
    location, the ball) to the keys linear interpolation needs to stay within it (quaternion components,
    metres, signal values). name: the take's name in Blender (default: take.name). frame_step: scene
    frames per take frame (1: a key on every scene frame; scene fps / take.fps plays the take in real
    time at the scene's rate, keys on fractional frames where the rates do not divide)."""
    started = time.perf_counter()
    take.validate()
    take_name = name or take.name
    check_skeleton(armature, take)
    if reduce_error is not None and not (np.isfinite(reduce_error) and reduce_error >= 0):
        raise CourtsideError(f"the reduction error must be a number >= 0, not {reduce_error}")
    frame_step = float(frame_step)
    if not (np.isfinite(frame_step) and frame_step > 0):
        raise CourtsideError(f"the frame step must be a number > 0, not {frame_step}")
    anim_data = armature.animation_data
    if anim_data is not None and getattr(anim_data, "use_tweak_mode", False):
        raise CourtsideError(f"armature '{armature.name}' is in NLA tweak mode; leave it (Tab in the NLA editor) "
                             "before baking")
    track = courtside_track(armature)
    old_strip = _strip_of_take(track, take_name)
    name_a = action_name(armature, take_name)
    existing = old_strip.action if old_strip is not None else _baked_action(name_a, take_name, "pose")
    if frame_start is None:
        frame_start = int(round(old_strip.frame_start)) if old_strip is not None else \
            (_next_free_frame(track, None) or scene.frame_start)
    frame_start = int(frame_start)
    frames = frame_start + np.arange(take.frames, dtype=np.float64) * frame_step
    frame_end = float(frames[-1])
    span = f"{frame_start}-{frame_end:g}"
    other = _taken_by(track, old_strip, frame_start, max(frame_end, frame_start + 1))
    if other is not None:
        raise CourtsideError(f"frames {span} of armature '{armature.name}''s {TRACK} track are "
                             f"taken by the strip '{other.name}'; bake at another start frame")
    pose, unreduced = _pose_curves(armature, take, frames, reduce_error)
    signals, unreduced_signals = _signal_curves(take, frames, reduce_error)
    for curve in pose + signals:
        curve.frames = curve.frames.astype(np.float32)
    has_ball = ball and take.ball is not None and np.isfinite(take.ball).all(axis=1).any()
    ball_obj = ball_of(armature)
    ball_track = courtside_track(ball_obj) if ball_obj is not None else None
    old_ball_strip = _strip_of_take(ball_track, take_name)
    if has_ball:
        ball_curves, unreduced_ball = _ball_curves(take, frames, reduce_error)
        for curve in ball_curves:
            curve.frames = curve.frames.astype(np.float32)
        ball_other = _taken_by(ball_track, old_ball_strip, frame_start, max(frame_end, frame_start + 1))
        if ball_other is not None:
            raise CourtsideError(f"frames {span} of ball '{ball_obj.name}''s {TRACK} track are "
                                 f"taken by the strip '{ball_other.name}'; bake at another start frame")
    else:
        ball_curves, unreduced_ball = [], 0

    # -- from here on Blender data changes --------------------------------------------------------------
    action, container = _emptied_action(existing, name_a)
    for bone in take.skeleton.names:
        armature.pose.bones[bone].rotation_mode = 'QUATERNION'
    for signal in take.signals():
        _, limits, description = _signal_kind(signal)
        ensure_property(armature, f"{PREFIX}{signal}", description, limits)
    keys = _write_curves(container, pose) + _write_curves(container, signals)
    action[TAKE_KEY] = take_name
    action[FPS_KEY] = float(take.fps)
    action[JOINTS_KEY] = json.dumps(list(take.skeleton.names))
    action[KIND_KEY] = "pose"
    _mark_timing(action, frame_step, take.frames)
    _set_range(action, frame_start, max(frame_end, frame_start + 1))
    track = courtside_track(armature, create=True)
    strip = _place_strip(armature, track, old_strip, take_name, frame_start, action)

    ball_action = ball_strip = None
    if has_ball:
        if ball_obj is None:
            ball_obj = ball_object.new_ball(scene, f"{armature.name} Ball")
            armature[BALL_KEY] = ball_obj
        ball_obj[OWNER_KEY] = armature.name
        name_b = f"{name_a} Ball"
        ball_existing = (old_ball_strip.action if old_ball_strip is not None
                         else _baked_action(name_b, take_name, "ball"))
        ball_action, ball_container = _emptied_action(ball_existing, name_b)
        keys += _write_curves(ball_container, ball_curves)
        ball_action[TAKE_KEY] = take_name
        ball_action[FPS_KEY] = float(take.fps)
        ball_action[KIND_KEY] = "ball"
        _mark_timing(ball_action, frame_step, take.frames)
        _set_range(ball_action, frame_start, max(frame_end, frame_start + 1))
        ball_strip = _place_strip(ball_obj, courtside_track(ball_obj, create=True), old_ball_strip, take_name,
                                  frame_start, ball_action)
        ball_obj.update_tag()
        ball_action.update_tag()
    elif old_ball_strip is not None:  # the take has no ball any more: its old ball strip goes
        old = old_ball_strip.action
        ball_track.strips.remove(old_ball_strip)
        if old is not None and old.users == 0:
            bpy.data.actions.remove(old)
    armature.update_tag()
    action.update_tag()
    return BakeResult(action=action, strip=strip, ball_object=ball_obj if has_ball else None,
                      ball_action=ball_action, keys=keys,
                      keys_before_reduction=unreduced + unreduced_signals + unreduced_ball,
                      frame_start=frame_start, frame_end=frame_end, replaced=existing is not None,
                      seconds=time.perf_counter() - started,
                      fcurves=len(pose) + len(signals) + len(ball_curves), ball_strip=ball_strip)


def remove_bake(armature, take_name: str) -> bool:
    """Delete a baked take from the armature (its strips and Actions, pose and ball); True when one was there."""
    found = False
    for obj, kind in ((armature, "pose"), (ball_of(armature), "ball")):
        track = courtside_track(obj) if obj is not None else None
        strip = _strip_of_take(track, take_name)
        if strip is None:
            continue
        action = strip.action
        track.strips.remove(strip)
        if action is not None and action.users == 0 and action.get(KIND_KEY) == kind:
            bpy.data.actions.remove(action)
        found = True
    return found


# -- a live recording as a Take ---------------------------------------------------------------------------------

def take_from_recording(session, index: int = 0, name: str | None = None) -> Take | None:
    """Character `index`'s recording of a LiveSession as a Take (30 frames a second); None when empty."""
    rec = session.recordings[index] if index < len(session.recordings) else None
    if rec is None or not len(rec):
        return None
    return rec.take(name or "live", session.skeleton, 1.0 / STEP_S)  # one recorded frame per live tick


# -- reading back ---------------------------------------------------------------------------------------------

def _curve_values(fcurve, frames: np.ndarray) -> np.ndarray:
    """The F-curve at `frames`: linear and constant keys in numpy, anything else with fcurve.evaluate."""
    points = fcurve.keyframe_points
    n = len(points)
    if n == 0:
        return np.full(len(frames), np.nan)
    co = np.empty(2 * n, dtype=np.float32)
    points.foreach_get("co", co)
    interpolation = np.empty(n, dtype=np.int32)
    points.foreach_get("interpolation", interpolation)
    key_frames, key_values = co[0::2].astype(np.float64), co[1::2].astype(np.float64)
    simple = (len(fcurve.modifiers) == 0 and fcurve.extrapolation == 'CONSTANT'
              and np.isin(interpolation[:-1], (_LINEAR, _CONSTANT)).all() and np.all(np.diff(key_frames) > 0))
    if not simple:
        return np.array([fcurve.evaluate(float(f)) for f in frames])
    values = np.interp(frames, key_frames, key_values)
    stepped = interpolation[:-1] == _CONSTANT
    if stepped.any():
        segment = np.clip(np.searchsorted(key_frames, frames, side="right") - 1, 0, n - 1)
        hold = (segment < n - 1) & stepped[np.minimum(segment, n - 2)]
        values = np.where(hold, key_values[segment], values)
    return values


def _fcurves(action) -> dict:
    container = channelbag(action)
    if container is None:
        return {}
    return {(f.data_path, f.array_index): f for f in container.fcurves}


def resolve_action(armature, strip_or_action=None):
    """(action, strip or None) for take_from_armature: a strip, an Action, or the active Action / the
    Courtside track's last strip."""
    if isinstance(strip_or_action, bpy.types.NlaStrip):
        if strip_or_action.action is None:
            raise CourtsideError(f"NLA strip '{strip_or_action.name}' has no Action")
        return strip_or_action.action, strip_or_action
    if isinstance(strip_or_action, bpy.types.Action):
        return strip_or_action, None
    if strip_or_action is not None:
        raise CourtsideError(f"not a strip or an Action: {strip_or_action!r}")
    anim_data = armature.animation_data
    if anim_data is not None and anim_data.action is not None:
        return anim_data.action, None
    track = courtside_track(armature)
    if track is not None and len(track.strips):
        strip = max(track.strips, key=lambda s: s.frame_start)
        return strip.action, strip
    raise CourtsideError(f"armature '{armature.name}' has no Action and no baked take")


def _joint_names(armature, action) -> list[str]:
    bones = armature.data.bones
    stored = action.get(JOINTS_KEY)
    if stored:
        try:
            names = json.loads(stored)
        except (TypeError, ValueError):
            names = None
        if isinstance(names, list) and names and all(bones.get(n) is not None for n in names):
            return names
    return [bones[i].name for i in bone_order(bones)]


def armature_skeleton(armature, names) -> Skeleton:
    """The skeleton of the joints `names` (parents first) in Take conventions: world-space rest
    offsets (the object's transform applied), each joint's parent its nearest ancestor among them."""
    bones = armature.data.bones
    index = {n: i for i, n in enumerate(names)}
    parents = nearest_parents(bones, names)
    if any(p >= i for i, p in enumerate(parents)):
        raise CourtsideError(f"armature '{armature.name}': the joints are not listed parents first")
    world = np.array(armature.matrix_world, dtype=np.float64)
    order = [bones.find(n) for n in names]
    rest = world @ _matrices(bones, "matrix_local")[order]
    heads = rest[:, :3, 3]
    parents_a = np.array(parents)
    offsets = heads - np.where(parents_a[:, None] >= 0, heads[np.maximum(parents_a, 0)], 0.0)
    tails = np.full_like(heads, np.nan)
    for j, n in enumerate(names):
        if not any(c.name in index for c in bones[n].children):
            tails[j] = (world @ np.append(np.array(bones[n].tail_local), 1.0))[:3] - heads[j]
    return Skeleton(names, parents, offsets, tails)


def _frames_of(action) -> np.ndarray:
    """The scene frames of the take's frames: a bake's own (start, step, count), else every whole frame of
    the Action's frame range."""
    start, end = action.frame_range
    step, count = action.get(STEP_KEY), action.get(FRAMES_KEY)
    if step and count:
        return float(start) + np.arange(int(count), dtype=np.float64) * float(step)
    start, end = int(round(start)), int(round(end))
    return np.arange(start, max(end, start) + 1, dtype=np.float64)


def _pose_from_curves(armature, names, skeleton, curves, frames):
    """(rotations, translations) of the take from the quaternion / location F-curves (the inverse of
    pose_basis); None when a bone is animated some other way (Euler, axis-angle, scale)."""
    bones = armature.pose.bones
    for n in names:
        path = bone_path(n)
        if bones[n].rotation_mode != 'QUATERNION':
            return None
        scale = [curves.get((f"{path}.scale", i)) for i in range(3)]
        if any(f is not None and np.abs(_curve_values(f, frames) - 1.0).max() > 1e-6 for f in scale):
            return None
    count = len(frames)
    basis_rot = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (count, len(names), 1))
    basis_loc = np.zeros((count, len(names), 3))
    for j, n in enumerate(names):
        path = bone_path(n)
        for i in range(4):  # a channel the Action does not key stays at rest (identity, no offset)
            fcurve = curves.get((f"{path}.rotation_quaternion", i))
            if fcurve is not None:
                basis_rot[:, j, i] = _curve_values(fcurve, frames)
        for i in range(3):
            fcurve = curves.get((f"{path}.location", i))
            if fcurve is not None:
                basis_loc[:, j, i] = _curve_values(fcurve, frames)
    basis_rot = quat.normalize(basis_rot)
    rest_rot, rest_head = rest_pose(armature, names)
    w_rot, w_scale, w_loc = _object_transform(armature)
    parents = skeleton.parents
    is_root = parents < 0
    rest_offsets = rest_head - np.where(is_root[:, None], 0.0, rest_head[np.maximum(parents, 0)])
    frame = quat.multiply(w_rot, rest_rot)  # S_j, as in pose_basis
    rotations = quat.multiply(quat.multiply(frame, basis_rot), quat.conjugate(frame))
    local_t = w_scale * quat.rotate(frame, basis_loc + quat.rotate(quat.conjugate(rest_rot), rest_offsets))
    translations = np.where(is_root[:, None], local_t + w_loc, local_t)
    return quat.make_continuous(quat.normalize(rotations)), translations


def _pose_evaluated(scene, armature, action, names, skeleton, frames):
    """(rotations, translations) from Blender's evaluated pose with `action` playing alone (constraints,
    drivers, any rotation mode); restores the Action, the NLA switch and the frame."""
    anim_data = armature.animation_data or armature.animation_data_create()
    saved = (anim_data.action, getattr(anim_data, "action_slot", None), anim_data.use_nla, scene.frame_current)
    bones = armature.pose.bones
    order = [bones.find(n) for n in names]
    rest = np.array(armature.matrix_world) @ _matrices(armature.data.bones, "matrix_local")[
        [armature.data.bones.find(n) for n in names]]
    sampled = np.empty((len(frames), len(names), 4, 4))
    try:
        anim.assign_action(armature, action)
        anim_data.use_nla = False
        for f, frame in enumerate(frames):
            whole = int(np.floor(frame))
            scene.frame_set(whole, subframe=float(frame - whole))
            sampled[f] = np.array(armature.matrix_world) @ _matrices(bones, "matrix")[order]
    finally:
        anim_data.use_nla = saved[2]
        anim_data.action = saved[0]
        if saved[0] is not None and saved[1] is not None and hasattr(anim_data, "action_slot"):
            anim_data.action_slot = saved[1]
        scene.frame_set(saved[3])

    def rotation(m):
        r = m[..., :3, :3]
        return quat.from_matrix(r / np.linalg.norm(r, axis=-2, keepdims=True))

    g_rot = quat.multiply(rotation(sampled), quat.conjugate(rotation(rest)))
    rotations, translations = local_from_world(skeleton.parents, g_rot, sampled[..., :3, 3])
    return quat.make_continuous(rotations), translations


def _signals_from_curves(curves, frames):
    """(contacts, phases, labels) from the courtside_* property curves; each None unless all its curves are there."""
    def read(props):
        found = [curves.get((f'["{PREFIX}{p}"]', 0)) for p in props]
        if any(f is None for f in found):
            return None
        return np.stack([_curve_values(f, frames) for f in found], axis=1)

    contacts = read([f"contact_{b}" for b in CONTACT_BONES])
    phases = read([f"phase_{b}_{k}" for b in CONTACT_BONES for k in ("sin", "cos")])
    labels = read([f"label_{label}" for label in LABELS])
    if phases is not None:
        phases = phases.reshape(len(frames), len(CONTACT_BONES), 2)
    return contacts, phases, labels


def ball_track_from_action(action, frames: np.ndarray) -> np.ndarray | None:
    """(F, 3) ball centre from a ball Action's location curves; NaN where hidden or outside its keys."""
    curves = _fcurves(action)
    location = [curves.get(("location", i)) for i in range(3)]
    if any(f is None or not len(f.keyframe_points) for f in location):
        return None
    track = np.stack([_curve_values(f, frames) for f in location], axis=1)
    low = max(f.keyframe_points[0].co[0] for f in location)
    high = min(f.keyframe_points[-1].co[0] for f in location)
    outside = (frames < low - 1e-3) | (frames > high + 1e-3)
    hide = curves.get(("hide_viewport", 0))
    hidden = _curve_values(hide, frames) > 0.5 if hide is not None and len(hide.keyframe_points) else \
        np.zeros(len(frames), dtype=bool)
    track[outside | hidden] = np.nan
    return track


def _ball_action_for(armature, take_name: str):
    ball = ball_of(armature)
    strip = _strip_of_take(courtside_track(ball), take_name) if ball is not None else None
    if strip is not None:
        return strip.action
    return None


def take_from_armature(scene, armature, strip_or_action=None, *, ball_action=None) -> Take:
    """A baked take (an NLA strip or an Action of the armature; default: its active Action, else the
    Courtside track's last strip) read back as a Take: the pose from its F-curves (quaternions and
    locations; other rotation modes or drivers through Blender's evaluated pose), the signals from the
    courtside_* property curves, the ball from the armature's ball object (or `ball_action`). The Take's
    frames are the Action's frame range; a strip's own time mapping (scale, repeat) is not applied."""
    if armature is None or armature.type != 'ARMATURE':
        raise CourtsideError(f"'{getattr(armature, 'name', armature)}' is not an armature")
    action, _strip = resolve_action(armature, strip_or_action)
    take_name = str(action.get(TAKE_KEY) or action.name)
    fps = float(action.get(FPS_KEY) or (scene.render.fps / scene.render.fps_base))
    frames = _frames_of(action)
    names = _joint_names(armature, action)
    skeleton = armature_skeleton(armature, names)
    curves = _fcurves(action)
    pose = _pose_from_curves(armature, names, skeleton, curves, frames)
    if pose is None:
        pose = _pose_evaluated(scene, armature, action, names, skeleton, frames)
    rotations, translations = pose
    contacts, phases, labels = _signals_from_curves(curves, frames)
    if ball_action is None and action.get(KIND_KEY) == "pose":
        ball_action = _ball_action_for(armature, take_name)
    ball = ball_track_from_action(ball_action, frames) if ball_action is not None else None
    return Take(name=take_name, skeleton=skeleton, rotations=rotations, translations=translations, fps=fps,
                ball=ball, contacts=contacts, phases=phases, labels=labels).validate()


def baked_strips(armature) -> list:
    """The strips of the armature's Courtside track, in time order."""
    track = courtside_track(armature)
    if track is None:
        return []
    return sorted((s for s in track.strips if s.action is not None), key=lambda s: s.frame_start)


def baked_takes(scene, armature) -> list[Take]:
    """Every take baked on the armature (the strips of its Courtside track, in time order); without any,
    its active Action as one take; none when it has neither."""
    strips = baked_strips(armature)
    if strips:
        return [take_from_armature(scene, armature, s) for s in strips]
    anim_data = armature.animation_data
    if anim_data is not None and anim_data.action is not None:
        return [take_from_armature(scene, armature, anim_data.action)]
    return []


__all__ = ["BakeResult", "bake_take", "remove_bake", "check_skeleton", "skeleton_difference", "take_from_armature",
           "take_from_recording", "baked_takes", "baked_strips", "ball_of", "courtside_track", "action_name",
           "armature_skeleton", "ball_track_from_action", "TRACK"]
