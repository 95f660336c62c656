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

Reading a baked take back is `data.takes` (`take_from_armature`, `baked_takes`).
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass

import bpy
import numpy as np

from ...core import keyreduce
from ...core.bonespace import pose_basis
from ...core.errors import CourtsideError
from ...core.take import Take
from ..data import anim
from ..data.ball import new_ball
from ..data.anim import PREFIX, SIGNAL_GROUP, ensure_property, write_step_keys
from ..data.armature import armature_rest, skeleton_difference
from ..data.convert import MOVING_BONE_M
from ..data.takes import (BALL_KEY, FPS_KEY, FRAMES_KEY, JOINTS_KEY, KIND_KEY, OWNER_KEY, STEP_KEY, TAKE_KEY, TRACK,
                          action_name, ball_of, baked_action, bone_path, courtside_track, strip_of_take)
from .live import STEP_S

BALL_GROUP = "Ball"
_HIDE_PATHS = ("hide_viewport", "hide_render")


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


# -- the skeleton check ------------------------------------------------------------------------------------------

def check_skeleton(armature, take: Take) -> None:
    """A CourtsideError unless the armature has every joint of the take with the same parents (its
    nearest ancestor among the take's joints). Extra bones (helpers, twist bones) are allowed: they
    stay in their rest pose."""
    if armature is None or getattr(armature, "type", None) != 'ARMATURE':
        raise CourtsideError(f"'{getattr(armature, 'name', armature)}' is not an armature")
    problem = skeleton_difference(armature, take.skeleton.names, take.skeleton.parents)
    if problem:
        raise CourtsideError(f"armature '{armature.name}' and clip '{take.name}' have different skeletons: {problem}")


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
    rest = armature_rest(armature, names)
    rotations, locations = pose_basis(take.skeleton.parents, take.rotations, take.translations, rest.rotations,
                                      rest.heads, rest.world)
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
    container = anim.channelbag(existing, create=True)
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
    old_strip = strip_of_take(track, take_name)
    name_a = action_name(armature, take_name)
    existing = old_strip.action if old_strip is not None else baked_action(name_a, take_name, "pose")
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
    old_ball_strip = strip_of_take(ball_track, take_name)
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
            ball_obj = new_ball(scene, f"{armature.name} Ball")
            armature[BALL_KEY] = ball_obj
        ball_obj[OWNER_KEY] = armature.name
        name_b = f"{name_a} Ball"
        ball_existing = (old_ball_strip.action if old_ball_strip is not None
                         else baked_action(name_b, take_name, "ball"))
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
        strip = strip_of_take(track, take_name)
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
