"""Core Clip <-> Blender armature + Action.

A Blender bone has a rest matrix M_j = (R_j, h_j) in armature space, and its pose is
P_parent @ M_parent^-1 @ M_j @ B_j, B_j being the keyed location / quaternion. `core.bonespace.
pose_basis` solves for B_j from the clip's local rotations and translations; `clip_from_armature`
goes the other way, from sampled pose matrices. The maths is numpy in core; Blender is touched only
to read rest matrices, to sample poses and to write F-curves in bulk.
"""
from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from ..core import quat
from ..core.clip import Clip, snap_fps
from ..core.errors import CourtsideError
from ..core.fbx_check import check_fbx
from ..core.bonespace import pose_basis
from ..core.skeleton import Skeleton, local_from_world
from . import anim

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


def nearest_parents(bones, names) -> list[int]:
    """Each bone's parent as an index into `names`: its nearest ancestor among them (-1: none), so
    helper bones between two joints (twist bones, a rig's extra hierarchy) are skipped."""
    index = {n: i for i, n in enumerate(names)}
    parents = []
    for n in names:
        parent = bones[n].parent
        while parent is not None and parent.name not in index:
            parent = parent.parent
        parents.append(index[parent.name] if parent is not None else -1)
    return parents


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


def _matrices(collection, attribute: str) -> np.ndarray:
    """(n, 4, 4) matrices of a bone collection in one call (foreach_get is column-major)."""
    flat = np.empty(len(collection) * 16, dtype=np.float32)
    collection.foreach_get(attribute, flat)
    return flat.reshape(-1, 4, 4).transpose(0, 2, 1).astype(np.float64)


def _rotation_quats(matrices: np.ndarray) -> np.ndarray:
    """Unit quaternions of the rotation part of (..., 4, 4) or (..., 3, 3) matrices with scale."""
    m = matrices[..., :3, :3]
    return quat.from_matrix(m / np.linalg.norm(m, axis=-2, keepdims=True))


def rest_pose(obj, names) -> tuple[np.ndarray, np.ndarray]:
    """Rest rotations (J, 4) and heads (J, 3) of the bones `names`, armature space."""
    bones = obj.data.bones
    matrices = _matrices(bones, "matrix_local")
    order = [bones.find(n) for n in names]
    missing = [n for n, i in zip(names, order) if i < 0]
    if missing:
        raise CourtsideError(f"armature '{obj.name}' has no bone '{missing[0]}'")
    matrices = matrices[order]
    return _rotation_quats(matrices), matrices[:, :3, 3]


def _object_transform(obj):
    """(rotation quaternion, uniform scale, translation) of the object's world matrix."""
    world = np.array(obj.matrix_world, dtype=np.float64)
    scale = float(np.cbrt(abs(np.linalg.det(world[:3, :3])))) or 1.0
    return _rotation_quats(world), scale, world[:3, 3]


# -- Clip -> Action ------------------------------------------------------------------------------

def write_clip_action(clip: Clip, obj, name: str):
    """A new Action named `name` that poses `obj` like `clip`, frame f of the clip at frame f + 1."""
    names = clip.skeleton.names
    rest_rot, rest_head = rest_pose(obj, names)
    rotations, locations = pose_basis(clip.skeleton.parents, clip.rotations, clip.translations, rest_rot,
                                      rest_head, _object_transform(obj))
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

def bone_order(bones) -> list[int]:
    """Bone indices with every parent before its children (Blender does not promise that order)."""
    index = {b.name: i for i, b in enumerate(bones)}
    order, stack = [], [index[b.name] for b in reversed(bones) if b.parent is None]
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(index[c.name] for c in reversed(bones[i].children))
    return order


def clip_from_armature(scene, obj, frames: range, fps: float, name: str, source: str) -> Clip:
    """Sample `obj`'s evaluated pose at `frames` into a Clip (rest pose = the armature's rest)."""
    bones = obj.data.bones
    order = bone_order(bones)
    index_of = {bones[i].name: k for k, i in enumerate(order)}
    names = [bones[i].name for i in order]
    parents = [index_of[bones[i].parent.name] if bones[i].parent else -1 for i in order]
    world0 = np.array(obj.matrix_world, dtype=np.float64)
    rest = world0 @ _matrices(bones, "matrix_local")[order]
    heads = rest[:, :3, 3]
    offsets = heads - np.where(np.array(parents)[:, None] >= 0, heads[np.maximum(parents, 0)], 0.0)
    tails = np.full_like(heads, np.nan)
    for k, i in enumerate(order):
        if not bones[i].children:  # leaf bones: the tail plays the End Site (standing height)
            tails[k] = (world0 @ np.append(np.array(bones[i].tail_local), 1.0))[:3] - heads[k]
    skeleton = Skeleton(names, parents, offsets, tails)

    pose_bones = obj.pose.bones
    pose_order = [pose_bones.find(n) for n in names]
    sampled = np.empty((len(frames), len(names), 4, 4))
    current = scene.frame_current
    try:
        for f, frame in enumerate(frames):
            scene.frame_set(frame)
            sampled[f] = np.array(obj.matrix_world) @ _matrices(pose_bones, "matrix")[pose_order]
    finally:
        scene.frame_set(current)
    g_pos = sampled[..., :3, 3]
    g_rot = quat.multiply(_rotation_quats(sampled), quat.conjugate(_rotation_quats(rest)))
    rotations, translations = local_from_world(skeleton.parents, g_rot, g_pos)
    return Clip(name=name, skeleton=skeleton, rotations=quat.make_continuous(rotations),
                translations=translations, fps=snap_fps(fps), source=source, unit_scale=1.0, unit_name="m")


def _importer_problem(error: RuntimeError) -> str:
    """One line from a bpy.ops RuntimeError: the report, or the last line of a Python traceback."""
    lines = [line.strip() for line in str(error).strip().splitlines() if line.strip()]
    if not lines:
        return "unknown error"
    line = lines[-1] if "Traceback" in lines[0] else lines[0]
    return line.removeprefix("Error: ")


@dataclass
class FbxArmature:
    """What Blender's FBX importer made for one file, and the clip sampled from it."""

    obj: object
    clip: Clip
    imported_actions: list = field(default_factory=list)


def import_fbx(context, path: Path) -> FbxArmature:
    """Import an FBX with Blender's importer and sample its animated armature into a Clip."""
    check_fbx(path)  # the importer trusts the file: junk offsets send it allocating gigabytes
    before = {a.as_pointer() for a in bpy.data.objects}
    try:
        result = bpy.ops.import_scene.fbx(filepath=str(path), use_anim=True)
    except RuntimeError as error:  # the importer's ERROR report, or its Python exception
        raise CourtsideError(f"Blender's FBX importer failed: {_importer_problem(error)}", path) from None
    if 'FINISHED' not in result:
        raise CourtsideError("Blender's FBX importer could not read the file", path)
    new = [o for o in bpy.data.objects if o.as_pointer() not in before]
    armatures = [o for o in new if o.type == 'ARMATURE']
    animated = [o for o in armatures if o.animation_data and o.animation_data.action]
    if not armatures:
        raise CourtsideError("the FBX file holds no armature", path)
    if not animated:
        raise CourtsideError("the FBX armature has no animation", path)
    if len(animated) > 1:
        raise CourtsideError(f"the FBX file holds {len(animated)} animated armatures; one per file is supported",
                             path)
    obj = animated[0]
    action = obj.animation_data.action
    start, end = (int(round(f)) for f in action.frame_range)
    scene = context.scene
    fps = scene.render.fps / scene.render.fps_base  # the importer set the file's rate
    clip = clip_from_armature(scene, obj, range(start, end + 1), fps, path.stem, str(path))
    return FbxArmature(obj=obj, clip=clip, imported_actions=[action])
