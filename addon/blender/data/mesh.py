"""Skinned meshes <-> Blender mesh objects on an armature (`core.skinning.SkinnedMesh`).

`mannequin_object` gives an armature its generated body (`core.mannequin`: a mesh parented to the
armature, an Armature modifier, a vertex group per bone), made once and reused; `armature_meshes`
reads the meshes a user skinned to an armature back as one SkinnedMesh for the USD export.
"""
from __future__ import annotations

import bpy
import numpy as np

from ...core.bonespace import skeleton_from_rest
from ...core.errors import CourtsideError
from ...core.mannequin import build_mannequin
from ...core.skinning import SkinnedMesh, strongest_influences
from .armature import bone_order

MANNEQUIN_KEY = "courtside_mannequin"  # marks the generated body, so it never counts as the user's mesh
MANNEQUIN_SUFFIX = " Body"
MANNEQUIN_COLOR = (0.18, 0.42, 0.85, 1.0)


def rest_skeleton(armature):
    """The armature's bones (parents first) as a Skeleton in armature space: what its meshes are bound in."""
    bones = armature.data.bones
    order = bone_order(bones)
    names = [bones[i].name for i in order]
    position = {n: k for k, n in enumerate(names)}
    parents = [position[bones[n].parent.name] if bones[n].parent else -1 for n in names]
    heads = np.array([bones[n].head_local for n in names], dtype=np.float64).reshape(-1, 3)
    tails = np.array([bones[n].tail_local for n in names], dtype=np.float64).reshape(-1, 3)
    leaves = [not bones[n].children for n in names]
    return skeleton_from_rest(names, parents, heads, tails, leaves, np.eye(4))


def mannequin_object(armature):
    """The armature's mannequin "<armature> Body" (made once, reused), deformed by the armature."""
    name = armature.name + MANNEQUIN_SUFFIX
    body = bpy.data.objects.get(name)
    if body is not None and body.type == 'MESH' and body.parent is armature and body.get(MANNEQUIN_KEY):
        return body
    skeleton = rest_skeleton(armature)
    mannequin = build_mannequin(skeleton, name=name)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(mannequin.points.tolist(), [], mannequin.face_indices.reshape(-1, 3).tolist())
    mesh.shade_smooth()
    mesh.update()
    body = bpy.data.objects.new(name, mesh)
    body[MANNEQUIN_KEY] = True
    for collection in armature.users_collection:
        collection.objects.link(body)
    body.parent = armature
    body.color = MANNEQUIN_COLOR
    groups = [body.vertex_groups.new(name=n) for n in skeleton.names]
    for v, (joints, weights) in enumerate(zip(mannequin.joint_indices.tolist(), mannequin.joint_weights.tolist())):
        for j, w in zip(joints, weights):
            if w > 0.0:
                groups[j].add([v], w, 'ADD')
    modifier = body.modifiers.new("Armature", 'ARMATURE')
    modifier.object = armature
    return body


def _deformed_by(obj, armature) -> bool:
    return obj.type == 'MESH' and not obj.get(MANNEQUIN_KEY) and any(
        m.type == 'ARMATURE' and m.object is armature for m in obj.modifiers)


def armature_meshes(armature, names) -> SkinnedMesh:
    """The meshes an Armature modifier binds to `armature` (the generated mannequin left out), as one
    SkinnedMesh in the rest frame of the armature's Skeleton (`data.armature.armature_skeleton`:
    armature space turned and scaled by the object's matrix), weighted to the joints `names`: a
    vertex group of a bone outside them counts for its nearest ancestor among them."""
    meshes = [o for o in bpy.data.objects if _deformed_by(o, armature)]
    if not meshes:
        raise CourtsideError(f"armature '{armature.name}' deforms no mesh (an Armature modifier on a mesh "
                             "pointing to it); pick the mannequin or no mesh")
    joint_of = _joint_of_bone(armature, names)
    linear = np.array(armature.matrix_world)[:3, :3]
    to_armature = np.array(armature.matrix_world.inverted())
    points, counts, corners, indices, weights, offset = [], [], [], [], [], 0
    for obj in meshes:
        mesh = obj.data
        co = np.empty(len(mesh.vertices) * 3)
        mesh.vertices.foreach_get("co", co)
        local = to_armature @ np.array(obj.matrix_world)
        co = co.reshape(-1, 3) @ local[:3, :3].T + local[:3, 3]
        points.append(co @ linear.T)
        loop_total = np.empty(len(mesh.polygons), dtype=np.int32)
        mesh.polygons.foreach_get("loop_total", loop_total)
        loop_vertex = np.empty(len(mesh.loops), dtype=np.int32)
        mesh.loops.foreach_get("vertex_index", loop_vertex)
        counts.append(loop_total)
        corners.append(loop_vertex + offset)
        group_joint = {g.index: joint_of.get(g.name) for g in obj.vertex_groups}
        idx, w = _vertex_influences(mesh, group_joint)
        indices.append(idx)
        weights.append(w)
        offset += len(mesh.vertices)
    width = max(i.shape[1] for i in indices)
    indices = np.concatenate([np.pad(i, ((0, 0), (0, width - i.shape[1]))) for i in indices])
    weights = np.concatenate([np.pad(w, ((0, 0), (0, width - w.shape[1]))) for w in weights])
    unweighted = int((weights.sum(axis=1) <= 0.0).sum())
    if unweighted:
        raise CourtsideError(f"{unweighted} vertices of the meshes on '{armature.name}' have no weight on any "
                             f"of its {len(names)} exported bones; weight them (or pick the mannequin)")
    indices, weights = strongest_influences(indices, weights)
    return SkinnedMesh(" + ".join(o.name for o in meshes), np.concatenate(points), np.concatenate(counts),
                       np.concatenate(corners), indices, weights)


def _joint_of_bone(armature, names) -> dict:
    """Bone name -> index in `names` of the bone or its nearest ancestor among them."""
    position = {n: k for k, n in enumerate(names)}
    out = {}
    for bone in armature.data.bones:
        b = bone
        while b is not None and b.name not in position:
            b = b.parent
        if b is not None:
            out[bone.name] = position[b.name]
    return out


def _vertex_influences(mesh, group_joint: dict):
    """(V, N) joint indices and weights from the vertex groups (N: the most groups on one vertex)."""
    rows = []
    for v in mesh.vertices:
        row: dict = {}  # two groups (a bone and its twist bone) may count for one joint: add them
        for g in v.groups:
            if group_joint.get(g.group) is not None and g.weight > 0.0:
                row[group_joint[g.group]] = row.get(group_joint[g.group], 0.0) + g.weight
        rows.append(list(row.items()))
    width = max([len(r) for r in rows] + [1])
    indices = np.zeros((len(rows), width), dtype=np.int64)
    weights = np.zeros((len(rows), width))
    for v, row in enumerate(rows):
        for k, (j, w) in enumerate(row):
            indices[v, k], weights[v, k] = j, w
    return indices, weights


__all__ = ["mannequin_object", "armature_meshes", "rest_skeleton", "MANNEQUIN_KEY"]
