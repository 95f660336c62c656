"""The one armature sampler: an armature's rest (bone frames, its Skeleton) and its evaluated pose, as arrays.

Bone matrices are read in one `foreach_get` call per collection; the maths on them (the Skeleton of
a rest, clip rotations from pose matrices, the object's transform) is `core.bonespace`'s.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...core.bonespace import locals_from_pose, rotation_of, skeleton_from_rest, split_transform
from ...core.errors import CourtsideError
from ...core.skeleton import Skeleton


@dataclass(frozen=True)
class ArmatureRest:
    """The rest of the bones `names` of an armature, what `core.bonespace.pose_basis` needs: rest
    rotations (J, 4) and heads (J, 3) in armature space, and the object's transform."""

    rotations: np.ndarray
    heads: np.ndarray
    world: tuple  # (rotation quaternion, uniform scale, translation)


def bone_matrices(collection, attribute: str) -> np.ndarray:
    """(n, 4, 4) matrices of a bone collection in one call (foreach_get is column-major)."""
    flat = np.empty(len(collection) * 16, dtype=np.float32)
    collection.foreach_get(attribute, flat)
    return flat.reshape(-1, 4, 4).transpose(0, 2, 1).astype(np.float64)


def _vectors(collection, attribute: str) -> np.ndarray:
    """(n, 3) vectors of a bone collection in one call."""
    flat = np.empty(len(collection) * 3, dtype=np.float32)
    collection.foreach_get(attribute, flat)
    return flat.reshape(-1, 3).astype(np.float64)


def _indices(collection, names, obj) -> list[int]:
    order = [collection.find(n) for n in names]
    missing = [n for n, i in zip(names, order) if i < 0]
    if missing:
        raise CourtsideError(f"armature '{obj.name}' has no bone '{missing[0]}'")
    return order


def object_transform(obj) -> tuple:
    """(rotation quaternion, uniform scale, translation) of the object's world matrix."""
    return split_transform(obj.matrix_world)


def rest_pose(obj, names) -> tuple[np.ndarray, np.ndarray]:
    """Rest rotations (J, 4) and heads (J, 3) of the bones `names`, armature space."""
    matrices = bone_matrices(obj.data.bones, "matrix_local")[_indices(obj.data.bones, names, obj)]
    return rotation_of(matrices), matrices[:, :3, 3]


def armature_rest(obj, names) -> ArmatureRest:
    rotations, heads = rest_pose(obj, names)
    return ArmatureRest(rotations, heads, object_transform(obj))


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


def bone_order(bones) -> list[int]:
    """Bone indices with every parent before its children (Blender does not promise that order)."""
    index = {b.name: i for i, b in enumerate(bones)}
    order, stack = [], [index[b.name] for b in reversed(bones) if b.parent is None]
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(index[c.name] for c in reversed(bones[i].children))
    return order


def skeleton_difference(obj, names, parents=None, whose: str = "the clip's") -> str | None:
    """What differs between the armature's bones and the joints `names` with `parents` (None: only
    the names are checked): a missing bone, or a bone whose nearest ancestor among the joints is
    another. Extra bones (helpers, twist bones) are allowed. None when they match."""
    bones = obj.data.bones
    missing = [n for n in names if bones.get(n) is None]
    if missing:
        shown = ", ".join(missing[:4]) + (", ..." if len(missing) > 4 else "")
        return f"the armature lacks {len(missing)} of {whose} {len(names)} bones ({shown})"
    if parents is None:
        return None
    owner = whose.removesuffix("'s")
    for n, p, q in zip(names, parents, nearest_parents(bones, names)):
        expected = names[p] if p >= 0 else None
        found = names[q] if q >= 0 else None
        if found != expected:
            return (f"bone '{n}' has the parent {repr(found) if found else 'none'} on the armature, "
                    f"{repr(expected) if expected else 'none'} in {owner}")
    return None


def armature_skeleton(obj, names) -> Skeleton:
    """The Skeleton of the joints `names` (parents first; each joint's parent its nearest ancestor
    among them) from the armature's rest, in the world's orientation and scale
    (`core.bonespace.skeleton_from_rest`)."""
    bones = obj.data.bones
    parents = nearest_parents(bones, names)
    if any(p >= i for i, p in enumerate(parents)):
        raise CourtsideError(f"armature '{obj.name}': the joints are not listed parents first")
    index = set(names)
    order = _indices(bones, names, obj)
    leaves = [not any(c.name in index for c in bones[n].children) for n in names]
    heads, tails = _vectors(bones, "head_local")[order], _vectors(bones, "tail_local")[order]
    return skeleton_from_rest(names, parents, heads, tails, leaves, np.array(obj.matrix_world))


def rest_world(obj, names) -> np.ndarray:
    """(J, 4, 4) rest matrices of the bones `names` in the world."""
    bones = obj.data.bones
    return np.array(obj.matrix_world) @ bone_matrices(bones, "matrix_local")[_indices(bones, names, obj)]


def sample_pose(scene, obj, names, frames) -> np.ndarray:
    """(F, J, 4, 4) evaluated pose matrices of the bones `names` in the world at scene `frames`
    (fractional frames as subframes); the scene frame is restored."""
    pose_bones = obj.pose.bones
    order = _indices(pose_bones, names, obj)
    sampled = np.empty((len(frames), len(names), 4, 4))
    current = scene.frame_current
    try:
        for f, frame in enumerate(frames):
            whole = int(np.floor(frame))
            scene.frame_set(whole, subframe=float(frame - whole))
            sampled[f] = np.array(obj.matrix_world) @ bone_matrices(pose_bones, "matrix")[order]
    finally:
        scene.frame_set(current)
    return sampled


def evaluated_pose(scene, obj, names, parents, frames) -> tuple[np.ndarray, np.ndarray]:
    """Clip local rotations and translations of the joints `names` from Blender's evaluated pose
    at `frames` (constraints, drivers, any rotation mode)."""
    return locals_from_pose(parents, sample_pose(scene, obj, names, frames), rest_world(obj, names))
