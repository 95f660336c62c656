"""The mannequin bound in the UsdSkel export: valid for USD's validators, and skinned by USD itself
(UsdSkel.SkinningQuery) to the points Courtside's numpy linear-blend skinning gives."""
import numpy as np
import pytest
from pxr import Usd, UsdGeom, UsdSkel

from addon.core.errors import CourtsideError
from addon.core.library import load_clip
from addon.core.mannequin import build_mannequin
from addon.core.retime import resample
from addon.core.skinning import SkinnedMesh, linear_blend_skinning
from addon.exporters.usd_mesh import read_usd_skinned_points
from addon.exporters.usd_skel import usd_names, usd_validation_report, write_usd
from clip_take import take_from_clip

TOLERANCE_M = 1e-4


@pytest.fixture(scope="module")
def takes(cmu):
    dribble = take_from_clip(resample(load_clip(cmu / "06_02.bvh"), 30.0), name="dribble").with_frames(slice(0, 60))
    walk = take_from_clip(resample(load_clip(cmu / "06_03.bvh"), 30.0), name="walk").with_frames(slice(30, 75))
    return dribble, walk


@pytest.fixture(scope="module")
def mannequin(takes):
    return build_mannequin(takes[0].skeleton)


def numpy_skinning(take, mesh):
    rot, pos = take.world()
    identity = np.tile([1.0, 0.0, 0.0, 0.0], (len(take.skeleton), 1))  # Courtside rests are unrotated
    return linear_blend_skinning(mesh, identity, take.skeleton.rest_positions(), rot, pos)


@pytest.mark.parametrize("up_axis", ["Z", "Y"])
def test_usd_skins_the_body_like_numpy_at_every_frame(tmp_path, takes, mannequin, up_axis):
    path = write_usd(tmp_path / "body.usdc", list(takes), up_axis=up_axis, mesh=mannequin)
    for take, variant in zip(takes, usd_names([t.name for t in takes])):
        skinned = read_usd_skinned_points(path, variant)
        expected = numpy_skinning(take, mannequin)
        assert skinned.shape == expected.shape == (take.frames, len(mannequin.points), 3)
        error = np.abs(skinned - expected).max()
        assert error < TOLERANCE_M, f"{variant}: USD skinning differs by {error * 1e3:.4f} mm"
        assert np.abs(expected - mannequin.points).max() > 0.5  # the body really moves


def test_the_bound_body_is_valid_and_carries_its_binding(tmp_path, takes, mannequin):
    path = write_usd(tmp_path / "body.usda", list(takes), mesh=mannequin)
    report = usd_validation_report(path)
    assert report.errors == [] and report.warnings == []
    stage = Usd.Stage.Open(str(path))
    body = stage.GetPrimAtPath("/Character/Body")
    assert body.IsA(UsdGeom.Mesh) and body.HasAPI(UsdSkel.BindingAPI)
    binding = UsdSkel.BindingAPI(body)
    assert binding.GetSkeletonRel().GetTargets() == ["/Character/Skeleton"]
    indices, weights = binding.GetJointIndicesPrimvar(), binding.GetJointWeightsPrimvar()
    assert indices.GetElementSize() == weights.GetElementSize() == 4
    assert indices.GetInterpolation() == weights.GetInterpolation() == UsdGeom.Tokens.vertex
    assert np.array_equal(np.array(indices.Get()).reshape(-1, 4), mannequin.joint_indices)
    assert np.array(binding.GetGeomBindTransformAttr().Get()).tolist() == np.eye(4).tolist()
    assert len(UsdGeom.Mesh(body).GetPointsAttr().Get()) == len(mannequin.points)
    # The body is the same in every variant: authored outside them.
    vset = stage.GetDefaultPrim().GetVariantSet("clip")
    vset.SetVariantSelection("walk")
    assert stage.GetPrimAtPath("/Character/Body").IsA(UsdGeom.Mesh)


def test_a_user_mesh_with_polygons_binds_too(tmp_path, takes):
    """A quad (a user's n-gon mesh) weighted to two joints, two influences per point."""
    take = takes[0]
    rest = take.skeleton.rest_positions()
    hips, head = take.skeleton.index("Hips"), take.skeleton.index("Head")
    points = rest[[hips, hips, head, head]] + [[0.1, 0, 0], [-0.1, 0, 0], [-0.1, 0, 0], [0.1, 0, 0]]
    mesh = SkinnedMesh("card", points, [4], [0, 1, 2, 3], [[hips, head]] * 4,
                       [[1.0, 0.0], [0.7, 0.3], [0.2, 0.8], [0.0, 1.0]])
    path = write_usd(tmp_path / "card.usda", [take], mesh=mesh)
    assert usd_validation_report(path).errors == []
    assert np.abs(read_usd_skinned_points(path) - numpy_skinning(take, mesh)).max() < TOLERANCE_M


def test_a_mesh_that_does_not_fit_the_skeleton_is_refused(tmp_path, takes, mannequin):
    joints = len(takes[0].skeleton)
    wrong = SkinnedMesh("wrong", mannequin.points, mannequin.face_counts, mannequin.face_indices,
                        np.full_like(mannequin.joint_indices, joints), mannequin.joint_weights)
    with pytest.raises(CourtsideError, match="weighted to joints the skeleton does not have"):
        write_usd(tmp_path / "wrong.usda", [takes[0]], mesh=wrong)
    unnormalised = SkinnedMesh("half", mannequin.points, mannequin.face_counts, mannequin.face_indices,
                               mannequin.joint_indices, mannequin.joint_weights * 0.5)
    with pytest.raises(CourtsideError, match="do not sum to 1"):
        write_usd(tmp_path / "half.usda", [takes[0]], mesh=unnormalised)
    assert not list(tmp_path.iterdir())
