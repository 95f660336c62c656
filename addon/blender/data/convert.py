"""Core Clip <-> Blender armature + Action.

A Blender bone has a rest matrix M_j = (R_j, h_j) in armature space, and its pose is
P_parent @ M_parent^-1 @ M_j @ B_j, B_j being the keyed location / quaternion. `core.bonespace.
pose_basis` solves for B_j from the clip's local rotations and translations; `clip_from_armature`
goes the other way, from sampled pose matrices (`armature.evaluated_pose`). The maths is numpy in
core; Blender is touched only to make bones, to read rest matrices, to sample poses and to write
F-curves in bulk.
"""
from __future__ import annotations

import contextlib

import bpy
import numpy as np

from ...core.bonespace import pose_basis
from ...core.clip import Clip, snap_fps
from ...core.errors import CourtsideError
from ...core.skeleton import Skeleton
from . import anim
from .armature import armature_rest, armature_skeleton, bone_order, evaluated_pose

SIGNATURE_KEY = "courtside_signature"
MIN_BONE_LENGTH = 0.01  # metres; Blender deletes zero-length bones when leaving edit mode
MOVING_BONE_M = 1e-5  # a bone whose keyed location stays below this is not given location keys


# -- Armatures ------------------------------------------------------------------------------

def armature_for_skeleton(context, skeleton: Skeleton, name: str):
    """The scene's armature for this skeleton (same signature), or a new one."""
    return find_armature(context.scene, skeleton) or new_armature(context, skeleton, name)


def find_armature(scene, skeleton: Skeleton):
    signature = skeleton.signature()
    for obj in scene.objects:
        if (obj.type == 'ARMATURE' and obj.get(SIGNATURE_KEY) == signature
                and all(name in obj.data.bones for name in skeleton.names)):
            return obj
    return None


def new_armature(context, skeleton: Skeleton, name: str):
    data = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, data)
    (context.collection or context.scene.collection).objects.link(obj)
    obj[SIGNATURE_KEY] = skeleton.signature()
    heads = skeleton.rest_positions()
    tails = bone_tails(skeleton, heads)
    with edit_mode(context, obj) as edit_bones:
        bones = []
        for name_j, head, tail in zip(skeleton.names, heads, tails):
            bone = edit_bones.new(name_j)
            bone.head, bone.tail, bone.roll = head.tolist(), tail.tolist(), 0.0
            bones.append(bone)
        for bone, parent in zip(bones, skeleton.parents):
            if parent >= 0:
                bone.parent = bones[parent]
        shortened = [n for n, b in zip(skeleton.names, bones) if b.name != n]
    if shortened:
        raise CourtsideError(f"joint name '{shortened[0]}' is too long for a Blender bone (63 bytes at most)")
    for pose_bone in obj.pose.bones:
        pose_bone.rotation_mode = 'QUATERNION'
    return obj


def bone_tails(skeleton: Skeleton, heads: np.ndarray) -> np.ndarray:
    """Tail of each bone: toward its child (mean of several), its End Site, else along its parent.

    Only the look of the rig depends on this: `pose_basis` works for any rest orientation.
    """
    offsets = np.linalg.norm(skeleton.offsets[skeleton.parents >= 0], axis=1)
    offsets = offsets[offsets > MIN_BONE_LENGTH]
    fallback_length = 0.5 * float(np.median(offsets)) if len(offsets) else 0.1
    tails = np.empty_like(heads)
    for j, parent in enumerate(skeleton.parents):
        children = skeleton.children(j)
        if children:
            target = heads[children].mean(axis=0)
        elif not np.isnan(skeleton.tails[j, 0]):
            target = heads[j] + skeleton.tails[j]
        else:
            target = heads[j]
        if np.linalg.norm(target - heads[j]) < MIN_BONE_LENGTH:
            direction = tails[parent] - heads[parent] if parent >= 0 else np.array([0.0, 0.0, 1.0])
            target = heads[j] + direction / np.linalg.norm(direction) * fallback_length
        tails[j] = target
    return tails


@contextlib.contextmanager
def edit_mode(context, obj):
    """Edit mode on `obj` for one pass over its edit bones, then back to object mode."""
    view_layer = context.view_layer
    previous = view_layer.objects.active
    if previous is not None and previous.mode != 'OBJECT':
        bpy.ops.object.mode_set(mode='OBJECT')
    view_layer.objects.active = obj
    with context.temp_override(active_object=obj, object=obj, selected_objects=[obj],
                               selected_editable_objects=[obj]):
        bpy.ops.object.mode_set(mode='EDIT')
        try:
            yield obj.data.edit_bones
        finally:
            bpy.ops.object.mode_set(mode='OBJECT')
    view_layer.objects.active = previous


# -- Clip -> Action ------------------------------------------------------------------------------

def write_clip_action(clip: Clip, obj, name: str):
    """A new Action named `name` that poses `obj` like `clip`, frame f of the clip at frame f + 1."""
    names = clip.skeleton.names
    rest = armature_rest(obj, names)
    rotations, locations = pose_basis(clip.skeleton.parents, clip.rotations, clip.translations, rest.rotations,
                                      rest.heads, rest.world)
    moving = np.abs(locations).max(axis=0).max(axis=-1) > MOVING_BONE_M
    moving |= clip.skeleton.parents < 0
    channels = []
    for j, bone in enumerate(names):
        path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"]'
        if moving[j]:
            channels.append((f"{path}.location", bone, locations[:, j]))
        channels.append((f"{path}.rotation_quaternion", bone, rotations[:, j]))
    action, container = anim.new_action(name)
    anim.write_channels(container, channels, np.arange(1, clip.frames + 1, dtype=np.float32))
    for bone in names:
        obj.pose.bones[bone].rotation_mode = 'QUATERNION'
    return action


# -- Armature + Action -> Clip (FBX) ------------------------------------------------------------------

def clip_from_armature(scene, obj, frames: range, fps: float, name: str, source: str) -> Clip:
    """Sample `obj`'s evaluated pose at `frames` into a Clip (rest pose = the armature's rest)."""
    bones = obj.data.bones
    names = [bones[i].name for i in bone_order(bones)]
    skeleton = armature_skeleton(obj, names)
    rotations, translations = evaluated_pose(scene, obj, names, skeleton.parents, frames)
    return Clip(name=name, skeleton=skeleton, rotations=rotations, translations=translations, fps=snap_fps(fps),
                source=source, unit_scale=1.0, unit_name="m")
