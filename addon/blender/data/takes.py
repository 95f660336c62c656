"""Baked takes on armatures: the Courtside NLA track, the keys a bake leaves on its Actions, and a
take read back into a core Take.

`take_from_armature` reads a baked take (or any Action with quaternion bone channels, such as an
imported clip's) back into a Take: the pose from its F-curves through `core.bonespace.clip_from_basis`
(other rotation modes, drivers: Blender's evaluated pose, `armature.evaluated_pose`), the signals from
the `courtside_*` property curves, the ball from the armature's ball object. `baked_takes` gives every
strip of the Courtside track. The exporters (USD, EXR) consume those; `jobs.bake` writes them.
"""
from __future__ import annotations

import json
from dataclasses import replace

import bpy
import numpy as np

from ...core.bonespace import clip_from_basis
from ...core.clip import snap_fps
from ...core.contacts import CONTACT_BONES
from ...core.errors import CourtsideError
from ...core.labels import LABELS, values_from_segments
from ...core.take import Take
from . import anim, library
from .anim import CONSTANT, LINEAR, PREFIX
from .armature import armature_rest, armature_skeleton, bone_order, evaluated_pose

TRACK = "Courtside"
TAKE_KEY = "courtside_take"  # on a baked Action: the take's name
FPS_KEY = "courtside_fps"
STEP_KEY = "courtside_frame_step"  # scene frames per take frame
FRAMES_KEY = "courtside_frames"  # the take's frame count
JOINTS_KEY = "courtside_joints"  # JSON list of the take's joints, in its order
KIND_KEY = "courtside_bake"  # "pose" or "ball"
BALL_KEY = "courtside_ball"  # on the armature: its ball object
OWNER_KEY = "courtside_armature"  # on a ball object: the armature it belongs to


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


def strip_of_take(track, take_name: str):
    if track is None:
        return None
    for strip in track.strips:
        if strip.action is not None and strip.action.get(TAKE_KEY) == take_name:
            return strip
    return None


def baked_action(name: str, take_name: str, kind: str):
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
              and np.isin(interpolation[:-1], (LINEAR, CONSTANT)).all() and np.all(np.diff(key_frames) > 0))
    if not simple:
        return np.array([fcurve.evaluate(float(f)) for f in frames])
    values = np.interp(frames, key_frames, key_values)
    stepped = interpolation[:-1] == CONSTANT
    if stepped.any():
        segment = np.clip(np.searchsorted(key_frames, frames, side="right") - 1, 0, n - 1)
        hold = (segment < n - 1) & stepped[np.minimum(segment, n - 2)]
        values = np.where(hold, key_values[segment], values)
    return values


def _fcurves(action) -> dict:
    container = anim.channelbag(action)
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
    rest = armature_rest(armature, names)
    return clip_from_basis(skeleton.parents, basis_rot, basis_loc, rest.rotations, rest.heads, rest.world)


def _pose_evaluated(scene, armature, action, names, skeleton, frames):
    """(rotations, translations) from Blender's evaluated pose with `action` playing alone (constraints,
    drivers, any rotation mode); restores the Action, the NLA switch and the frame."""
    anim_data = armature.animation_data or armature.animation_data_create()
    saved = (anim_data.action, getattr(anim_data, "action_slot", None), anim_data.use_nla)
    try:
        anim.assign_action(armature, action)
        anim_data.use_nla = False
        return evaluated_pose(scene, armature, names, skeleton.parents, frames)
    finally:
        anim_data.use_nla = saved[2]
        anim_data.action = saved[0]
        if saved[0] is not None and saved[1] is not None and hasattr(anim_data, "action_slot"):
            anim_data.action_slot = saved[1]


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
    strip = strip_of_take(courtside_track(ball), take_name) if ball is not None else None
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


def take_from_entry(scene, entry) -> Take:
    """The library entry's clip as a Take: its Action's pose and analysis curves, its label segments
    (when it has any) and its ball object's track."""
    if entry.armature is None or entry.action is None:
        raise CourtsideError(f"clip '{entry.name}' has lost its armature or Action; re-import it", entry.filepath)
    ball_action = None
    ball = entry.ball_object
    if ball is not None and ball.animation_data is not None:
        ball_action = ball.animation_data.action
    take = take_from_armature(scene, entry.armature, entry.action, ball_action=ball_action)
    changes = {"name": entry.name}
    if entry.fps > 0:
        changes["fps"] = snap_fps(entry.fps)
    if len(entry.segments):
        changes["labels"] = values_from_segments(library.segments_of(entry), take.frames).astype(np.float32)
    return replace(take, **changes).validate()


ALL_TAKES = "__ALL__"


def takes_to_export(scene, armature, which: str) -> list[Take]:
    """The armature's baked takes (or its active Action), all or the one named `which`."""
    takes = baked_takes(scene, armature)
    if not takes:
        raise CourtsideError(f"armature '{armature.name}' has nothing to export: bake a take or give it an Action")
    if which in (ALL_TAKES, "", "NONE"):
        return takes
    chosen = [t for t in takes if t.name == which]
    if not chosen:
        chosen = [t for t in takes if which in (t.name, action_name(armature, t.name))]
    if not chosen:
        raise CourtsideError(f"armature '{armature.name}' has no baked take '{which}' "
                             f"(have: {', '.join(t.name for t in takes)})")
    return chosen
