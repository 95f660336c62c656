"""A skinned body in the UsdSkel export: a UsdGeomMesh bound to the Skeleton, and its read-back.

Layer 2 like `usd_skel` (pxr imported inside the functions). The mesh is `core.skinning.SkinnedMesh`:
the mannequin (`core.mannequin`) or a user's mesh read from Blender. It sits beside the Skeleton,
outside the take variants (one body for every take):

    /Character/Body   Mesh, SkelBindingAPI: skel:skeleton, skel:joints, primvars:skel:jointIndices and
                      primvars:skel:jointWeights (vertex interpolation, elementSize = influences per
                      point), primvars:skel:geomBindTransform (identity: the points are in the
                      skeleton's rest frame), primvars:displayColor
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.errors import CourtsideError
from ..core.skinning import SkinnedMesh

BODY_NAME = "Body"
BODY_COLOR = (0.18, 0.42, 0.85)  # the contact sheet's blue


def _turn(v: np.ndarray) -> np.ndarray:
    """Z up -> Y up, (x, y, z) -> (x, z, -y): the turn `usd_skel` gives the skeleton's roots."""
    return np.stack([v[..., 0], v[..., 2], -v[..., 1]], axis=-1)


def check_mesh(mesh: SkinnedMesh, joints: int, path) -> None:
    """A mesh's influences must name the skeleton's joints and sum to 1; its faces its points."""
    if len(mesh.points) == 0 or len(mesh.face_counts) == 0:
        raise CourtsideError(f"mesh '{mesh.name}' has no points or no faces", path)
    if mesh.joint_indices.min() < 0 or mesh.joint_indices.max() >= joints:
        raise CourtsideError(f"mesh '{mesh.name}' is weighted to joints the skeleton does not have", path)
    if mesh.face_indices.min() < 0 or mesh.face_indices.max() >= len(mesh.points) or mesh.face_counts.min() < 3:
        raise CourtsideError(f"mesh '{mesh.name}' has a face with a missing point or fewer than 3 corners", path)
    if not np.allclose(mesh.joint_weights.sum(axis=1), 1.0, atol=1e-5) or not np.isfinite(mesh.points).all():
        raise CourtsideError(f"mesh '{mesh.name}' has points whose weights do not sum to 1, or are not finite", path)


def write_skinned_mesh(stage, root_path, skeleton_path, mesh: SkinnedMesh, joints: list[str], y_up: bool):
    """Define /<root>/Body from `mesh`, bound to the Skeleton at `skeleton_path` (joint order `joints`)."""
    from pxr import Gf, UsdGeom, UsdSkel, Vt

    points = _turn(mesh.points) if y_up else mesh.points
    points32 = np.ascontiguousarray(points, dtype=np.float32) + np.float32(0.0)  # no "-0" in .usda
    body = UsdGeom.Mesh.Define(stage, root_path.AppendChild(BODY_NAME))
    body.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points32))
    body.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(mesh.face_counts.astype(np.int32)))
    body.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(mesh.face_indices.astype(np.int32)))
    body.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)  # a polygon body, not a subdivision cage
    body.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)  # counter-clockwise corners face outward
    # The extent of the rest points; UsdSkel consumers pad it with the skeleton's motion themselves.
    body.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*points32.min(axis=0).tolist()),
                                         Gf.Vec3f(*points32.max(axis=0).tolist())]))
    body.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant).Set(Vt.Vec3fArray([Gf.Vec3f(*BODY_COLOR)]))
    body.GetPrim().SetCustomDataByKey("courtside:meshName", mesh.name)
    binding = UsdSkel.BindingAPI.Apply(body.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skeleton_path])
    binding.CreateJointsAttr(Vt.TokenArray(joints))
    influences = mesh.influences
    binding.CreateJointIndicesPrimvar(False, influences).Set(
        Vt.IntArray.FromNumpy(np.ascontiguousarray(mesh.joint_indices, dtype=np.int32).ravel()))
    binding.CreateJointWeightsPrimvar(False, influences).Set(
        Vt.FloatArray.FromNumpy(np.ascontiguousarray(mesh.joint_weights, dtype=np.float32).ravel()))
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
    return body


def read_usd_skinned_points(path, variant: str | None = None, *, variant_set: str = "clip") -> np.ndarray:
    """The body's points skinned by USD itself (UsdSkel.Cache -> SkinningQuery.ComputeSkinnedPoints) at
    every time sample of the selected (or the given) take's animation, (F, V, 3) in Courtside's Z-up
    world; the independent check of what a UsdSkel viewer draws."""
    from pxr import Usd, UsdGeom, UsdSkel

    from .usd_skel import _open, _skel_root

    stage = _open(path)
    prim = _skel_root(stage, path)
    if variant is not None:
        stage.SetEditTarget(stage.GetSessionLayer())  # select without touching the file's layer
        prim.GetVariantSets().GetVariantSet(variant_set).SetVariantSelection(variant)
    body = prim.GetChild(BODY_NAME)
    if not body or not body.IsA(UsdGeom.Mesh):
        raise CourtsideError(f"the SkelRoot holds no '{BODY_NAME}' mesh", path)
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(prim)
    try:
        cache.Populate(root, Usd.TraverseInstanceProxies())
    except TypeError:  # older USD (Blender 4.2's): no predicate argument
        cache.Populate(root)
    skinning = cache.GetSkinningQuery(body)
    skel_query = cache.GetSkelQuery(UsdSkel.BindingAPI(body).GetInheritedSkeleton())
    anim = skel_query.GetAnimQuery()
    if not skinning or not anim:
        raise CourtsideError("the body is not bound to an animated skeleton", Path(path))
    rest = UsdGeom.Mesh(body).GetPointsAttr().Get()
    frames = []
    for t in anim.GetJointTransformTimeSamples() or [Usd.TimeCode.Default().GetValue()]:
        time = Usd.TimeCode(t)
        points = type(rest)(rest)  # ComputeSkinnedPoints writes into the array it is given
        if not skinning.ComputeSkinnedPoints(skel_query.ComputeSkinningTransforms(time), points, time):
            raise CourtsideError(f"USD could not skin the body at time {t:g}", Path(path))
        frames.append(np.array(points, dtype=np.float64))
    skinned = np.stack(frames)
    if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y:  # back to Z up: (x, y, z) -> (x, -z, y)
        skinned = np.stack([skinned[..., 0], -skinned[..., 2], skinned[..., 1]], axis=-1)
    return skinned


__all__ = ["write_skinned_mesh", "read_usd_skinned_points", "check_mesh", "BODY_NAME"]
