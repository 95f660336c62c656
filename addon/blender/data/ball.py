"""The clip's ball as an animated sphere the user can edit, and its track read back from the scene.

One ball object per clip ("<clip> Ball", in the "Courtside" collection), its location keyed at
every frame where the ball is known (Blender frames 1..F, like the clip's Action). Frames where
the ball is unknown get no location key and are hidden (Disable in Viewports / Renders keyed on),
so an unsolved range is visible as such and never filled in with an invented ball.

Whether the user edited the ball is told by a digest of its keys stored when Courtside wrote
them: once it differs, the object is the user's and re-analysis reads the ball from it instead of
overwriting it.
"""
from __future__ import annotations

import hashlib

import bmesh
import bpy
import numpy as np

from ...core.ball import BALL_RADIUS_M
from . import anim

COLLECTION = "Courtside"
DIGEST_KEY = "courtside_keys_digest"
_HIDE_PATHS = ("hide_viewport", "hide_render")


def ball_name(entry) -> str:
    return f"{entry.name} Ball"


def find_ball(entry):
    """The entry's ball object (its pointer, else an object of the expected name), or None."""
    if entry.ball_object is not None:
        return entry.ball_object
    return bpy.data.objects.get(ball_name(entry))


# -- Making and keying ------------------------------------------------------------------------------

def courtside_collection(scene):
    collection = bpy.data.collections.get(COLLECTION) or bpy.data.collections.new(COLLECTION)
    if collection.name not in scene.collection.children and scene.collection.children.find(collection.name) < 0:
        scene.collection.children.link(collection)
    return collection


def _sphere_mesh(name: str):
    mesh = bpy.data.meshes.new(name)
    bm = bmesh.new()
    try:
        bmesh.ops.create_uvsphere(bm, u_segments=24, v_segments=12, radius=BALL_RADIUS_M)
        bm.to_mesh(mesh)
    finally:
        bm.free()
    for polygon in mesh.polygons:
        polygon.use_smooth = True
    return mesh


def new_ball(scene, name: str):
    obj = bpy.data.objects.new(name, _sphere_mesh(name))
    courtside_collection(scene).objects.link(obj)
    return obj


def _ball_channels(obj, name: str):
    """The ball's Action channels, emptied: its current Action reused, else a new one."""
    anim_data = obj.animation_data
    action = anim_data.action if anim_data is not None else None
    if action is None:
        action, container = anim.new_action(name)
        anim.assign_action(obj, action)
        return container
    container = anim.channelbag(action, create=True)
    container.fcurves.clear()
    return container


def write_track(scene, entry, positions: np.ndarray):
    """Key the entry's ball at the known frames of `positions` (F, 3; NaN unknown); returns the object.

    No object is made for a ball unknown at every frame; an existing one is emptied and hidden.
    """
    known = ~np.isnan(positions).any(axis=1)
    obj = find_ball(entry)
    if obj is None and not known.any():
        return None
    if obj is None:
        obj = new_ball(scene, ball_name(entry))
    entry.ball_object = obj
    container = _ball_channels(obj, ball_name(entry))
    frames = np.arange(1, len(positions) + 1, dtype=np.float32)
    if known.any():
        anim.write_channels(container, [("location", "Ball", positions[known])], frames[known])
    if not known.all():
        hidden = (~known).astype(np.float32)
        for path in _HIDE_PATHS:
            anim.write_step_keys(anim.new_fcurve(container, path, 0, "Ball"), frames, hidden)
    else:
        obj.hide_viewport = obj.hide_render = False
    obj[DIGEST_KEY] = keys_digest(obj)
    obj.update_tag()  # new curves (hide keys) and properties: re-evaluate the object
    return obj


# -- Was it edited? ------------------------------------------------------------------------------------

def keys_digest(obj) -> str:
    """A fingerprint of what moves the ball: its keys, parent and constraints."""
    digest = hashlib.sha1()
    digest.update(repr((obj.parent.name if obj.parent else None, [c.name for c in obj.constraints])).encode())
    action = obj.animation_data.action if obj.animation_data else None
    if action is not None:
        for fcurve in sorted(anim.channelbag(action, create=True).fcurves, key=lambda f: (f.data_path, f.array_index)):
            points = fcurve.keyframe_points
            co = np.empty(2 * len(points), dtype=np.float32)
            points.foreach_get("co", co)
            digest.update(f"{fcurve.data_path}[{fcurve.array_index}]{fcurve.mute}".encode())
            digest.update(co.tobytes())
    return digest.hexdigest()


def is_edited(obj) -> bool:
    """True when the user changed the ball since Courtside keyed it (or made it themselves)."""
    return obj.get(DIGEST_KEY) != keys_digest(obj)


# -- Reading it back -------------------------------------------------------------------------------------

def _keyed_range(obj) -> tuple[float, float] | None:
    action = obj.animation_data.action if obj.animation_data else None
    if action is None:
        return None
    ranges = [tuple(f.range()) for f in anim.channelbag(action, create=True).fcurves
              if f.data_path == "location" and len(f.keyframe_points)]
    if not ranges:
        return None
    return min(r[0] for r in ranges), max(r[1] for r in ranges)


def sample_world_track(scene, obj, frames: int) -> np.ndarray | None:
    """(frames, 3) world location at Blender frames 1..frames; NaN where the ball is hidden, outside
    its keyed range or not a number. None when its location is not animated at all."""
    keyed = _keyed_range(obj)
    if keyed is None:
        return None
    track = np.full((frames, 3), np.nan)
    current = scene.frame_current
    try:
        for f in range(frames):
            frame = f + 1
            scene.frame_set(frame)
            if obj.hide_viewport or not keyed[0] - 1e-3 <= frame <= keyed[1] + 1e-3:
                continue
            track[f] = np.array(obj.matrix_world.translation)
    finally:
        scene.frame_set(current)
    return track


# -- Visibility ----------------------------------------------------------------------------------------

def show_only_active_ball(scene) -> None:
    """Hide the balls of the other clips (view-layer hiding: the animated hide keys stay the clip's own)."""
    library = getattr(scene, "courtside", None)
    if library is None:
        return
    for index, entry in enumerate(library.clips):
        obj = entry.ball_object
        if obj is None:
            continue
        for view_layer in scene.view_layers:
            try:  # (view_layer.objects may not list an object linked a moment ago: no test first)
                obj.hide_set(index != library.active_clip_index, view_layer=view_layer)
            except RuntimeError:  # not in this view layer (its collection excluded)
                pass
