"""`courtside retarget`: BVH and USD takes onto BVH and .blend rigs, read back; bad rigs named, nothing written."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from addon.core.library import load_clip
from courtside.cli import main
from addon.core.retarget import retarget
from courtside.commands.retarget import read_take, read_target
from courtside.commands.synthesize import write_motion_bvh

from retarget_rigs import TARGETS, unreal_rig

REPO = Path(__file__).resolve().parents[1]


def _rig_bvh(path, skeleton):
    write_motion_bvh(path, skeleton, np.tile([1.0, 0, 0, 0], (1, len(skeleton), 1)), skeleton.offsets[None, 0], None)
    return path


@pytest.fixture(scope="module")
def takes(tmp_path_factory):
    """Four seconds of the showcase as a BVH (synthesize) and as a USD (bake)."""
    folder = tmp_path_factory.mktemp("takes")
    assert main(["synthesize", "--controls", "showcase", "--seconds", "4", "--out", str(folder / "show.bvh"),
                 "--quiet"]) == 0
    assert main(["bake", "--controls", "showcase", "--seconds", "4", "--out", str(folder), "--quiet"]) == 0
    return folder / "show.bvh", folder / "showcase_seed0.usda"


def test_usd_take_reads_as_usd_evaluates_it(takes):
    from addon.exporters.usd_skel import read_usd_world_positions

    take = read_take(takes[1])
    usd = next(iter(read_usd_world_positions(takes[1]).values()))  # UsdSkel's own evaluation
    assert take.frames == len(usd) == 120
    np.testing.assert_allclose(take.world()[1], usd, atol=1e-5)
    assert take.contacts is not None and np.isfinite(take.ball).all()


@pytest.mark.parametrize("name", ["unreal", "mixamo"])
def test_bvh_take_onto_bvh_rig_reads_back(takes, tmp_path, name, capsys):
    rig = _rig_bvh(tmp_path / f"{name}.bvh", TARGETS[name]())
    out = tmp_path / "out.bvh"
    assert main(["retarget", "--take", str(takes[0]), "--target", str(rig), "--out", str(out)]) == 0
    assert "planted foot frames pinned" in capsys.readouterr().out
    clip = load_clip(out, use_sidecar=False, remove_tpose=False)
    assert clip.frames == 120 and sorted(clip.skeleton.names) == sorted(TARGETS[name]().names)
    assert np.isfinite(clip.ball).all()
    hips = clip.skeleton.index(clip.roles["hips"])
    assert np.ptp(clip.world()[1][:, hips, :2], axis=0).max() > 0.2  # the hips travel (root motion kept)
    # The file holds the retarget's pose (6 decimals); on the Unreal rig the root is on the floor under the
    # pelvis, the pelvis's own position channels hold the rest of its motion.
    expected = retarget(read_take(takes[0]), read_target(rig)).take
    body = [n for n in expected.skeleton.names if n != "root"]
    np.testing.assert_allclose(clip.world()[1][:, [clip.skeleton.index(n) for n in body]],
                               expected.world()[1][:, [expected.skeleton.index(n) for n in body]], atol=1e-4)
    if name == "unreal":
        root = clip.skeleton.index("root")
        np.testing.assert_allclose(clip.translations[:, root, 2], 0.0, atol=1e-6)
        np.testing.assert_allclose(clip.translations[:, root, :2], clip.world()[1][:, hips, :2], atol=1e-6)
        assert np.ptp(clip.translations[:, hips, 2]) > 0.01  # the pelvis moves up and down under its root


def test_usd_take_to_usd_out(takes, tmp_path):
    rig = _rig_bvh(tmp_path / "unreal.bvh", unreal_rig())
    out = tmp_path / "out.usda"
    assert main(["retarget", "--take", str(takes[1]), "--target", str(rig), "--out", str(out), "--quiet"]) == 0
    back = read_take(out)
    assert sorted(back.skeleton.names) == sorted(unreal_rig().names) and back.contacts is not None


def test_rig_without_legs_is_named_and_nothing_is_written(takes, tmp_path, capsys):
    from addon.core.skeleton import Skeleton

    torso = Skeleton(["Hips", "Spine", "Head", "LeftArm", "LeftForeArm", "LeftHand"], [-1, 0, 1, 1, 3, 4],
                     [[0, 0, 1], [0, 0, 0.3], [0, 0, 0.3], [0.2, 0, 0], [0, 0, -0.3], [0, 0, -0.25]])
    path = _rig_bvh(tmp_path / "rig.bvh", torso)
    out = tmp_path / "out.bvh"
    assert main(["retarget", "--take", str(takes[0]), "--target", str(path), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "not a humanoid" in err and "left_upper_leg, left_lower_leg, left_foot" in err and "right_hand" in err
    assert not out.exists()


def test_bone_map_preset_that_leaves_chains_empty(takes, tmp_path, capsys):
    from addon.core.retarget_map import BoneMap, save_bone_map, auto_map

    rig = unreal_rig()
    chains = {c: v for c, v in auto_map(rig).chains.items() if c not in ("left_foot", "right_hand")}
    preset = save_bone_map(tmp_path, BoneMap("partial", chains))
    out = tmp_path / "out.bvh"
    assert main(["retarget", "--take", str(takes[0]), "--target", str(_rig_bvh(tmp_path / "rig.bvh", rig)),
                 "--map", str(preset), "--out", str(out)]) == 1
    assert "no bones for left_foot, right_hand" in capsys.readouterr().err and not out.exists()


@pytest.mark.blender
def test_blend_rig_through_blender(takes, tmp_path):
    """A .blend with two armatures (bones from the Unreal-named test rig, rolled; one in centimetres),
    read by Blender: the one picked is retargeted onto, the centimetre one refused; the same rig as FBX."""
    rig = unreal_rig()
    blend = tmp_path / "rig.blend"
    heads = rig.rest_positions().tolist()
    script = f"""
import bpy, numpy as np
names, parents, heads = {list(rig.names)!r}, {rig.parents.tolist()!r}, np.array({heads!r})
bpy.ops.wm.read_factory_settings(use_empty=True)
for name, scale in (("Rig", 1.0), ("RigCm", 100.0)):
    arm = bpy.data.armatures.new(name); obj = bpy.data.objects.new(name, arm)
    bpy.context.scene.collection.objects.link(obj); bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    for i, (n, p) in enumerate(zip(names, parents)):
        b = arm.edit_bones.new(n); b.head = heads[i] * scale; b.tail = (heads[i] + [0, 0.05, 0.02]) * scale
        b.roll = 0.3 * i
        if p >= 0: b.parent = arm.edit_bones[names[p]]
    bpy.ops.object.mode_set(mode="OBJECT")
bpy.ops.wm.save_as_mainfile(filepath={str(blend)!r})
for obj in bpy.data.objects:
    obj.select_set(obj.name == "Rig")
bpy.ops.export_scene.fbx(filepath={str(blend.with_suffix(".fbx"))!r}, use_selection=True, object_types={{'ARMATURE'}},
                         add_leaf_bones=False)
"""
    made = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert blend.is_file(), made.stderr[-2000:]
    out = tmp_path / "out.bvh"

    def retarget(*extra, rig=blend):
        return subprocess.run([sys.executable, "-m", "courtside", "retarget", "--take", str(takes[0]), "--target",
                               str(rig), "--out", str(out), *extra], cwd=REPO, capture_output=True, text=True,
                              timeout=300)

    run = retarget()
    assert run.returncode == 1 and "--armature (armatures: Rig, RigCm)" in run.stderr and not out.exists()
    run = retarget("--armature", "RigCm")
    assert run.returncode == 1 and "other units" in run.stderr and not out.exists()
    run = retarget("--armature", "Rig")
    assert run.returncode == 0, run.stderr[-2000:]
    clip = load_clip(out, use_sidecar=False, remove_tpose=False)
    assert sorted(clip.skeleton.names) == sorted(rig.names)
    assert "leg ratio 1.080" in run.stdout
    out.unlink()
    run = retarget(rig=blend.with_suffix(".fbx"))  # the same armature through Blender's FBX importer
    assert run.returncode == 0 and "leg ratio 1.080" in run.stdout, run.stderr[-2000:]
    assert sorted(load_clip(out, use_sidecar=False, remove_tpose=False).skeleton.names) == sorted(rig.names)
    baked = tmp_path / "baked.blend"
    run = subprocess.run([sys.executable, "-m", "courtside", "retarget", "--take", str(takes[0]), "--target",
                          str(blend), "--armature", "Rig", "--out", str(baked)], cwd=REPO, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0 and "baked onto 'Rig'" in run.stdout, run.stderr[-2000:]
    check = subprocess.run([sys.executable, "-c", f"""
import bpy
bpy.ops.wm.open_mainfile(filepath={str(baked)!r})
rig = bpy.data.objects["Rig"]
print("STRIPS", [s.action.name for t in rig.animation_data.nla_tracks for s in t.strips])
print("UNTOUCHED", bpy.data.objects["RigCm"].animation_data is None)
"""], capture_output=True, text=True, timeout=300)
    assert "STRIPS ['" in check.stdout and "UNTOUCHED True" in check.stdout, check.stdout[-2000:] + check.stderr[-2000:]
