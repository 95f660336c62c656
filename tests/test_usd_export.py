"""USD export of real CMU takes, read back through USD's own skeleton evaluation (UsdSkel), not
Courtside's forward kinematics, and checked by USD's validation framework."""
from dataclasses import replace

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdSkel

from addon.core.analysis import analyze_clip
from addon.core.errors import CourtsideError
from addon.core.library import load_clip
from addon.core.retime import resample
from addon.core.skeleton import Skeleton
from addon.exporters.usd_skel import (BALL_RADIUS, read_usd_world_positions, usd_names, usd_validation_report,
                                      validate_usd, write_usd)
from clip_take import take_from_clip

TOLERANCE = 1e-4  # metres: 0.1 mm


@pytest.fixture(scope="module")
def dribble(cmu):
    """06_02 at 30 Hz with its analysis (ball, contacts, phases, labels), cut to 120 frames; the
    ball is unknown on frames 10..19 so the hidden-ball path is exercised."""
    clip = resample(load_clip(cmu / "06_02.bvh"), 30.0)
    take = take_from_clip(clip, analyze_clip(clip), name="06_02 dribble").with_frames(slice(0, 120))
    ball = take.ball.copy()
    ball[10:20] = np.nan
    return replace(take, ball=ball)


@pytest.fixture(scope="module")
def walk(cmu):
    """06_03 at 30 Hz, 90 frames, no analysis: no ball, no signals."""
    clip = resample(load_clip(cmu / "06_03.bvh"), 30.0)
    return take_from_clip(clip, name="06_03@30hz").with_frames(slice(30, 120))


def leftovers(folder, keep=()):
    return sorted(p for p in (q.name for q in folder.iterdir()) if p not in keep)


@pytest.mark.parametrize("up_axis", ["Z", "Y"])
@pytest.mark.parametrize("ext", [".usda", ".usdc"])
def test_readback_matches_forward_kinematics_at_every_frame(tmp_path, dribble, up_axis, ext):
    path = write_usd(tmp_path / f"take{ext}", [dribble], up_axis=up_axis)
    (variant,) = usd_names([dribble.name])
    read = read_usd_world_positions(path)
    assert list(read) == [variant]
    expected = dribble.world()[1]
    assert read[variant].shape == expected.shape == (120, 31, 3)
    error = np.abs(read[variant] - expected).max()
    assert error < TOLERANCE, f"max readback error {error * 1000:.4f} mm"
    assert leftovers(tmp_path) == [f"take{ext}"]


def test_every_variant_reads_back_its_own_take(tmp_path, dribble, walk):
    path = write_usd(tmp_path / "takes.usdc", [dribble, walk])
    variants = usd_names([dribble.name, walk.name])
    assert variants == ["_06_02_dribble", "_06_03_30hz"]
    read = read_usd_world_positions(path)
    assert list(read) == variants
    for take, variant in zip([dribble, walk], variants):
        assert np.abs(read[variant] - take.world()[1]).max() < TOLERANCE
    assert read[variants[1]].shape[0] == 90
    only = read_usd_world_positions(path, variant=variants[1])
    assert list(only) == [variants[1]] and np.array_equal(only[variants[1]], read[variants[1]])
    # The first take's variant is the one selected in the file.
    stage = Usd.Stage.Open(str(path))
    assert stage.GetDefaultPrim().GetVariantSet("clip").GetVariantSelection() == variants[0]
    assert stage.GetEndTimeCode() == 119  # the longest take
    with pytest.raises(CourtsideError, match="no variant 'nope'"):
        read_usd_world_positions(path, variant="nope")


def test_stage_layout_and_metadata(tmp_path, dribble):
    path = write_usd(tmp_path / "take.usda", [dribble])
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert (stage.GetTimeCodesPerSecond(), stage.GetFramesPerSecond()) == (30.0, 30.0)
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, 119.0)
    root = stage.GetDefaultPrim()
    assert root.GetPath() == Sdf.Path("/Character") and root.IsA(UsdSkel.Root)
    assert root.GetVariantSets().GetVariantSet("clip").GetVariantNames() == ["_06_02_dribble"]
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Character/Skeleton"))
    joints = list(skel.GetJointsAttr().Get())
    assert joints[:3] == ["Hips", "Hips/LHipJoint", "Hips/LHipJoint/LeftUpLeg"]
    assert list(skel.GetPrim().GetAttribute("courtside:jointNames").Get()) == list(dribble.skeleton.names)
    bind = np.array(skel.GetBindTransformsAttr().Get())
    assert np.abs(bind[:, 3, :3] - dribble.skeleton.rest_positions()).max() < 1e-12
    rest = np.array(skel.GetRestTransformsAttr().Get())
    assert np.abs(rest[:, 3, :3] - dribble.skeleton.offsets).max() < 1e-12
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/Character/Animations/_06_02_dribble"))
    assert list(anim.GetJointsAttr().Get()) == joints
    assert UsdSkel.BindingAPI(skel).GetAnimationSourceRel().GetTargets() == [anim.GetPath()]
    assert anim.GetPrim().GetCustomDataByKey("courtside:takeName") == "06_02 dribble"
    assert list(anim.GetPrim().GetCustomDataByKey("courtside:labels")) == ["stand", "move", "dribble", "hold", "shoot"]
    # Rotations are the take's local quaternions (w, x, y, z) stored as GfQuatf at float precision.
    q = anim.GetRotationsAttr().Get(57)[5]
    expected = dribble.rotations[57, 5]
    got = np.array([q.GetReal(), *q.GetImaginary()])
    assert np.abs(got - expected).max() < 1e-7
    assert len(anim.GetRotationsAttr().GetTimeSamples()) == 120


def test_y_up_turns_the_bind_pose_and_the_ball(tmp_path, dribble):
    path = write_usd(tmp_path / "take.usda", [dribble], up_axis="Y")
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    bind = np.array(UsdSkel.Skeleton(stage.GetPrimAtPath("/Character/Skeleton")).GetBindTransformsAttr().Get())
    rest = dribble.skeleton.rest_positions()
    assert np.abs(bind[:, 3, :3] - np.stack([rest[:, 0], rest[:, 2], -rest[:, 1]], -1)).max() < 1e-12
    head = dribble.skeleton.index("Head")
    assert bind[head, 3, 1] - bind[0, 3, 1] > 0.4 and abs(bind[head, 3, 2]) < 0.1  # the head is up the Y axis now
    ball = UsdGeom.Xform(stage.GetPrimAtPath("/Character/Ball")).GetOrderedXformOps()[0]
    b = dribble.ball[40].astype(np.float32)
    assert tuple(ball.Get(40)) == (b[0], b[2], -b[1])


def test_ball_samples_and_visibility(tmp_path, dribble):
    path = write_usd(tmp_path / "take.usdc", [dribble])
    stage = Usd.Stage.Open(str(path))
    xform = UsdGeom.Xform(stage.GetPrimAtPath("/Character/Ball"))
    (op,) = xform.GetOrderedXformOps()
    known = np.flatnonzero(np.isfinite(dribble.ball).all(axis=1))
    assert len(known) == 110
    assert op.GetAttr().GetTimeSamples() == [float(f) for f in known]
    samples = np.array([op.Get(int(f)) for f in known], dtype=np.float32)
    assert np.array_equal(samples, dribble.ball[known].astype(np.float32))
    visible = [xform.ComputeVisibility(f) for f in range(120)]
    assert [f for f, v in enumerate(visible) if v == UsdGeom.Tokens.invisible] == list(range(10, 20))
    sphere = UsdGeom.Sphere(stage.GetPrimAtPath("/Character/Ball/Sphere"))
    assert sphere.GetRadiusAttr().Get() == BALL_RADIUS


def test_signals_are_float_curves_on_the_animation(tmp_path, dribble):
    path = write_usd(tmp_path / "take.usdc", [dribble])
    stage = Usd.Stage.Open(str(path))
    anim = stage.GetPrimAtPath("/Character/Animations/_06_02_dribble")
    signals = dribble.signals()
    assert len(signals) == 20
    assert list(anim.GetCustomDataByKey("courtside:signals")) == list(signals)
    for name, values in signals.items():
        attr = anim.GetAttribute(f"courtside:{name}")
        assert attr.IsCustom() and attr.GetTypeName() == Sdf.ValueTypeNames.Float
        got = np.array([attr.Get(f) for f in range(120)], dtype=np.float32)
        assert np.array_equal(got, values), name
    assert signals["contact_ball"].max() == 1.0  # the real dribble: the curves are not all zero


def test_one_variant_per_take_has_only_what_the_take_has(tmp_path, dribble, walk):
    path = write_usd(tmp_path / "takes.usda", [dribble, walk])
    stage = Usd.Stage.Open(str(path))
    vset = stage.GetDefaultPrim().GetVariantSet("clip")
    assert stage.GetPrimAtPath("/Character/Ball")
    vset.SetVariantSelection("_06_03_30hz")
    assert not stage.GetPrimAtPath("/Character/Ball")  # the walk has no ball
    anim = stage.GetPrimAtPath("/Character/Animations/_06_03_30hz")
    assert not [a for a in anim.GetAttributes() if a.GetName().startswith("courtside:")]
    assert not stage.GetPrimAtPath("/Character/Animations/_06_02_dribble")


@pytest.mark.parametrize("up_axis", ["Z", "Y"])
def test_usd_validation_finds_no_errors(tmp_path, dribble, walk, up_axis):
    path = write_usd(tmp_path / "takes.usdc", [dribble, walk], up_axis=up_axis)
    report = usd_validation_report(path)
    assert report.errors == [] and report.warnings == []
    assert validate_usd(path) == []
    assert {"usdSkelValidators:SkelBindingApiValidator", "usdSkelValidators:SkelBindingApiAppliedValidator",
            "usdGeomValidators:StageMetadataChecker", "usdValidation:StageMetadataChecker"} <= set(report.validators)


def test_usd_validation_looks_inside_every_variant(tmp_path, dribble, walk):
    """A problem in a take that is not the selected one is still found, and says which take."""
    path = write_usd(tmp_path / "takes.usda", [dribble, walk])
    layer = Sdf.Layer.FindOrOpen(str(path))
    stage = Usd.Stage.Open(layer)
    vset = stage.GetDefaultPrim().GetVariantSet("clip")
    vset.SetVariantSelection("_06_03_30hz")
    with vset.GetVariantEditContext():
        mesh = UsdGeom.Xform.Define(stage, "/Character/Body").GetPrim()
        mesh.CreateRelationship("skel:skeleton").SetTargets(["/Character/Skeleton"])  # no SkelBindingAPI
    vset.SetVariantSelection("_06_02_dribble")
    layer.Save()
    errors = validate_usd(path)
    assert len(errors) == 1 and errors[0].startswith("[_06_03_30hz] ") and "/Character/Body" in errors[0]


def test_usd_validation_reports_a_broken_skeleton(tmp_path):
    """The validators really run: a skel: relationship without SkelBindingAPI is an error."""
    stage = Usd.Stage.CreateNew(str(tmp_path / "broken.usda"))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    root = UsdSkel.Root.Define(stage, "/Character")
    stage.SetDefaultPrim(root.GetPrim())
    skel = UsdSkel.Skeleton.Define(stage, "/Character/Skeleton")
    skel.GetPrim().CreateRelationship("skel:animationSource").SetTargets(["/Character/Anim"])
    stage.Save()
    errors = validate_usd(tmp_path / "broken.usda")
    assert len(errors) == 1 and "SkelBindingAPI" in errors[0] and "/Character/Skeleton" in errors[0]


# ----------------------------------------------------------------------------------------- errors

def assert_names_the_file(exc, path):
    assert exc.value.path == str(path) and str(path) in str(exc.value)


def test_existing_file_needs_overwrite(tmp_path, dribble, walk):
    path = write_usd(tmp_path / "take.usda", [walk])
    before = path.read_bytes()
    with pytest.raises(CourtsideError, match="exists; pass overwrite") as exc:
        write_usd(path, [dribble])
    assert_names_the_file(exc, path)
    assert path.read_bytes() == before and leftovers(tmp_path) == ["take.usda"]
    write_usd(path, [dribble], overwrite=True)
    assert list(read_usd_world_positions(path)) == ["_06_02_dribble"]
    assert leftovers(tmp_path) == ["take.usda"]


@pytest.mark.parametrize("where", ["parent_is_a_file", "missing_folder"])
def test_unwritable_place_is_a_clear_error(tmp_path, dribble, where):
    (tmp_path / "file").write_text("not a folder")
    path = tmp_path / ("file" if where == "parent_is_a_file" else "missing") / "take.usdc"
    with pytest.raises(CourtsideError, match="cannot write here") as exc:
        write_usd(path, [dribble])
    assert_names_the_file(exc, path)
    assert leftovers(tmp_path) == ["file"]


def test_a_failed_rename_leaves_no_temporary_file(tmp_path, dribble, monkeypatch):
    import os
    def refuse(src, dst):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(os, "replace", refuse)
    path = tmp_path / "take.usdc"
    with pytest.raises(CourtsideError, match="No space left") as exc:
        write_usd(path, [dribble])
    assert_names_the_file(exc, path)
    assert leftovers(tmp_path) == []


def test_empty_and_missing_takes_are_errors(tmp_path, dribble):
    path = tmp_path / "take.usda"
    with pytest.raises(CourtsideError, match="no takes") as exc:
        write_usd(path, [])
    assert_names_the_file(exc, path)
    with pytest.raises(CourtsideError, match="'06_02 dribble' is empty") as exc:
        write_usd(path, [dribble.with_frames(slice(0, 0))])
    assert_names_the_file(exc, path)
    assert leftovers(tmp_path) == []


def test_takes_with_different_skeletons_are_an_error(tmp_path, dribble, walk):
    names = list(walk.skeleton.names)
    names[names.index("Head")] = "Skull"
    other = replace(walk, name="renamed", skeleton=Skeleton(names, walk.skeleton.parents, walk.skeleton.offsets))
    path = tmp_path / "takes.usdc"
    with pytest.raises(CourtsideError, match="'06_02 dribble' and 'renamed' have different skeletons") as exc:
        write_usd(path, [dribble, other])
    assert_names_the_file(exc, path)
    assert leftovers(tmp_path) == []


def test_bad_extension_and_axis(tmp_path, dribble):
    with pytest.raises(CourtsideError, match="must end in .usda"):
        write_usd(tmp_path / "take.fbx", [dribble])
    with pytest.raises(CourtsideError, match="up axis"):
        write_usd(tmp_path / "take.usd", [dribble], up_axis="X")
    assert leftovers(tmp_path) == []


def test_plain_usd_extension_writes_crate(tmp_path, dribble):
    path = write_usd(tmp_path / "take.usd", [dribble])
    assert path.read_bytes()[:8] == b"PXR-USDC"
    assert np.abs(read_usd_world_positions(path)["_06_02_dribble"] - dribble.world()[1]).max() < TOLERANCE


BLENDER_SCRIPT = """
import json, sys
sys.path[:0] = [{pxr_site!r}, {repo!r}]
import bpy  # Blender's process: its own pxr, not usd-core's
import numpy as np
import pxr
from pxr import Usd
from addon.core.library import load_clip
from addon.core.retime import resample
from addon.core.take import Take
from addon.exporters.usd_skel import read_usd_world_positions, usd_validation_report, write_usd
clip = resample(load_clip({bvh!r}), 30.0)
take = Take(clip.name, clip.skeleton, clip.rotations, clip.translations, clip.fps).with_frames(slice(0, 60))
out = {{"pxr": pxr.__file__, "version": list(Usd.GetVersion())}}
for axis in "ZY":
    path = write_usd({folder!r} + "/blender_" + axis + ".usdc", [take], up_axis=axis)
    (read,) = read_usd_world_positions(path).values()
    report = usd_validation_report(path)
    out[axis] = [float(np.abs(read - take.world()[1]).max()), report.errors, len(report.validators)]
print("RESULT " + json.dumps(out))
from courtside.blender_session import leave; leave(0)  # bpy 4.2 / 4.5 cannot exit by themselves
"""


@pytest.mark.blender  # runs Blender (bpy or its blender_ext.py)
def test_the_same_module_runs_on_blenders_own_pxr(tmp_path, cmu):
    """Inside Blender the exporter gets Blender's pxr (another USD version): same file, same result."""
    import importlib.util
    import json
    import subprocess
    import sys
    from pathlib import Path

    bpy_dir = Path(importlib.util.find_spec("bpy").origin).parent
    sites = sorted(bpy_dir.glob("*/python/lib/python3*/site-packages/pxr"))
    if not sites and (bpy_dir / "4.2").is_dir():
        pytest.skip("the bpy 4.2 wheel ships no pxr module (4.5 and 5.0 do)")
    assert sites, f"no pxr inside the bpy module at {bpy_dir}"
    script = BLENDER_SCRIPT.format(pxr_site=str(sites[0].parent), repo=str(Path(__file__).resolve().parents[1]),
                                   bvh=str(cmu / "06_02.bvh"), folder=str(tmp_path))
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    lines = [line for line in run.stdout.splitlines() if line.startswith("RESULT ")]
    assert lines, run.stderr[-3000:]
    result = json.loads(lines[-1][len("RESULT "):])
    assert result["pxr"].startswith(str(bpy_dir))
    for axis in "ZY":
        error, errors, validators = result[axis]
        assert error < TOLERANCE and errors == [] and validators >= 20, (axis, result)  # 20 in USD 0.25 (Blender 4.5)
