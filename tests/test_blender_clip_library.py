"""The Blender side of the clip library: armatures, Actions, the import operator, the command.

Runs Blender in this process (the bpy module, imported once); every test starts from an empty
factory scene. Poses are compared as world joint positions at every frame.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path

import struct

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

import bpy  # noqa: E402

import addon  # noqa: E402
from addon.blender.data import anim, convert, prefs  # noqa: E402
from addon.blender.jobs.import_job import ImportJob  # noqa: E402
from addon.blender.ops import import_ops  # noqa: E402
from addon.core.library import load_clip  # noqa: E402
from addon.core.fbx_check import MAGIC, check_fbx  # noqa: E402
from courtside.commands import import_library  # noqa: E402

from blender_fixtures import registered  # noqa: E402,F401

pytestmark = pytest.mark.blender

TOLERANCE_M = 1e-3  # 1 mm
# Measured: core FK vs Blender's BVH importer 0.0007 mm; our armature vs core FK 0.0008 mm (float32
# F-curves); BVH -> FBX (bake, no simplify) -> our import 0.05 mm. All far inside 1 mm.


# Imports write sidecars next to the mocap: every test here reads the clips from a writable copy
# (conftest's cmu_copy), never from ../shared, whatever its permissions.
CMU_DIR: Path = Path()


@pytest.fixture(scope="module", autouse=True)
def clip_folder(cmu_copy):
    global CMU_DIR
    CMU_DIR = cmu_copy
    yield cmu_copy


def cmu(name: str) -> Path:
    path = CMU_DIR / name
    assert path.is_file(), f"test data missing: {path}"
    return path


@pytest.fixture(autouse=True)
def empty_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert hasattr(bpy.types.Scene, "courtside"), "registration did not survive read_factory_settings"
    yield bpy.context.scene


def import_clips(*names: str, directory: Path | None = None, **options):
    return bpy.ops.courtside.import_clips(files=[{"name": n} for n in names],
                                          directory=f"{directory or CMU_DIR}/", **options)


def world_joint_positions(obj, names, frames) -> np.ndarray:
    """(len(frames), J, 3) world positions of the bones' heads, in the order of `names`."""
    scene = bpy.context.scene
    pose_bones = obj.pose.bones
    order = [pose_bones.find(n) for n in names]
    assert min(order) >= 0, "armature is missing bones"
    heads = np.empty(len(pose_bones) * 3, dtype=np.float32)
    out = np.empty((len(frames), len(names), 3))
    for i, frame in enumerate(frames):
        scene.frame_set(frame)
        pose_bones.foreach_get("head", heads)
        world = np.array(obj.matrix_world)
        out[i] = heads.reshape(-1, 3)[order] @ world[:3, :3].T + world[:3, 3]
    return out


def data_state() -> dict:
    """What an import may change, to compare before and after a failed one."""
    library = bpy.context.scene.courtside
    return {
        "objects": sorted(o.name for o in bpy.data.objects),
        "actions": sorted(a.name for a in bpy.data.actions),
        "armatures": sorted(a.name for a in bpy.data.armatures),
        "library": [(c.name, c.filepath, c.frames) for c in library.clips],
        "active_actions": {o.name: o.animation_data.action.name for o in bpy.data.objects
                           if o.animation_data and o.animation_data.action},
    }


# -- Poses --------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["06_02.bvh", "06_13.bvh"])
def test_core_forward_kinematics_matches_blenders_bvh_importer(name):
    clip = load_clip(cmu(name), remove_tpose=False)
    result = bpy.ops.import_anim.bvh(filepath=str(cmu(name)), global_scale=clip.unit_scale,
                                     rotate_mode='QUATERNION', frame_start=1)
    assert result == {'FINISHED'}
    obj = bpy.context.object
    # File frame f is Blender frame f + 1.
    blender = world_joint_positions(obj, clip.skeleton.names, range(1, clip.frames + 1))
    error = np.abs(blender - clip.world_positions()).max()
    assert error < TOLERANCE_M, f"{name}: {error * 1000:.4f} mm"


def test_operator_armature_poses_like_core_forward_kinematics():
    assert import_clips("06_02.bvh") == {'FINISHED'}
    entry = bpy.context.scene.courtside.clips[0]
    clip = load_clip(cmu("06_02.bvh"))
    ours = world_joint_positions(entry.armature, clip.skeleton.names, range(1, clip.frames + 1))
    error = np.abs(ours - clip.world_positions()).max()
    assert error < TOLERANCE_M, f"{error * 1000:.4f} mm"
    assert all(pb.rotation_mode == 'QUATERNION' for pb in entry.armature.pose.bones)


def channels(action):
    """The F-curve container: the first slot's channelbag (layered Actions, 4.4+), else the Action."""
    if anim.is_layered(action):
        return action.layers[0].strips[0].channelbag(action.slots[0])
    return action


def test_action_is_layered_linear_and_keys_every_frame():
    import_clips("06_02.bvh")
    entry = bpy.context.scene.courtside.clips[0]
    action = entry.action
    assert entry.armature.animation_data.action == action
    if anim.is_layered(action):  # 4.4+: a slot, one layer, one strip; before: F-curves on the Action
        assert entry.armature.animation_data.action_slot == action.slots[0]
    fcurves = channels(action).fcurves
    # 31 quaternions, and a location only for the root (the only joint with position channels).
    assert len(fcurves) == 31 * 4 + 3
    assert sorted({f.data_path for f in fcurves if f.data_path.endswith(".location")}) == [
        'pose.bones["Hips"].location']
    for fcurve in fcurves[:5]:
        assert len(fcurve.keyframe_points) == 721
        assert {k.interpolation for k in fcurve.keyframe_points} == {'LINEAR'}
        assert tuple(fcurve.range()) == (1.0, 721.0)
        assert fcurve.group.name in entry.armature.data.bones


# -- The import operator -----------------------------------------------------------------------

def test_import_one_clip_makes_armature_action_and_library_entry(empty_scene):
    assert import_clips("06_02.bvh") == {'FINISHED'}
    armatures = [o for o in bpy.data.objects if o.type == 'ARMATURE']
    assert len(armatures) == 1 and [a.name for a in bpy.data.actions] == ["06_02"]
    (entry,) = empty_scene.courtside.clips
    assert (entry.name, entry.frames, entry.fps, entry.tpose_frame) == ("06_02", 721, 120.0, 0)
    assert entry.duration == pytest.approx(721 / 120)
    assert entry.filepath == str(cmu("06_02.bvh")) and entry.ball_source == "none"
    assert entry.armature == armatures[0] and entry.action.name == "06_02"
    assert entry.unit_scale == pytest.approx(0.0254 / 0.45)
    assert json.loads(entry.roles_json)["left_hand"] == "LeftHand"
    signature = load_clip(cmu("06_02.bvh")).skeleton.signature()
    assert entry.skeleton_signature == signature == armatures[0][convert.SIGNATURE_KEY]
    assert (empty_scene.frame_start, empty_scene.frame_end, empty_scene.render.fps) == (1, 721, 120)
    assert entry.action.users >= 1  # kept in a saved .blend even when not on the armature


def test_clips_of_one_skeleton_share_an_armature_and_selection_switches_action(empty_scene):
    assert import_clips("06_02.bvh", "06_03.bvh") == {'FINISHED'}
    assert len([o for o in bpy.data.objects if o.type == 'ARMATURE']) == 1
    assert sorted(a.name for a in bpy.data.actions) == ["06_02", "06_03"]
    library = empty_scene.courtside
    rig = library.clips[0].armature
    assert library.clips[1].armature == rig
    assert rig.animation_data.action.name == "06_03" and empty_scene.frame_end == 527  # last one shown

    library.active_clip_index = 0
    assert rig.animation_data.action.name == "06_02"
    if anim.is_layered(library.clips[0].action):
        assert rig.animation_data.action_slot == library.clips[0].action.slots[0]
    assert (empty_scene.frame_start, empty_scene.frame_end) == (1, 721)
    library.active_clip_index = 1
    assert rig.animation_data.action.name == "06_03" and empty_scene.frame_end == 527


def test_importing_a_folder_takes_every_mocap_file_and_writes_sidecars(tmp_path):
    for name in ("06_02.bvh", "07_01.bvh"):
        shutil.copy(cmu(name), tmp_path / name)
    (tmp_path / "notes.txt").write_text("not mocap")
    assert bpy.ops.courtside.import_clips(directory=f"{tmp_path}/") == {'FINISHED'}
    assert [c.name for c in bpy.context.scene.courtside.clips] == ["06_02", "07_01"]
    # 07_01 is another performer: another skeleton, another armature.
    assert len({c.armature.name for c in bpy.context.scene.courtside.clips}) == 2
    assert sorted(p.name for p in tmp_path.glob("*.courtside.json")) == ["06_02.courtside.json",
                                                                       "07_01.courtside.json"]


def test_read_only_folder_gives_a_warning_not_a_failure(read_only_copy):
    before = sorted(os.listdir(read_only_copy))
    job = ImportJob(bpy.context, [read_only_copy / "06_02.bvh"], write_sidecars=True)
    job.run(bpy.context)
    assert job.done and len(job.built) == 1
    assert len(job.warnings) == 1 and str(read_only_copy) in job.warnings[0]
    assert "sidecars not written" in job.warnings[0]
    assert sorted(os.listdir(read_only_copy)) == before


def test_sidecar_folder_option_puts_sidecars_there(tmp_path):
    job = ImportJob(bpy.context, [cmu("06_02.bvh")], sidecar_folder=tmp_path)
    job.run(bpy.context)
    assert job.warnings == [] and (tmp_path / "06_02.courtside.json").is_file()


def test_preferences_fall_back_to_defaults_when_not_enabled_in_preferences():
    assert prefs.ADDON_ID == "addon"  # registered from the source tree
    assert prefs.ADDON_ID not in bpy.context.preferences.addons
    assert prefs.get_prefs().sidecar_folder == "" and prefs.sidecar_folder() is None


# -- Bad input leaves nothing behind ---------------------------------------------------------------

def write_truncated(folder: Path) -> Path:
    lines = cmu("06_02.bvh").read_text().splitlines()
    path = folder / "truncated.bvh"
    path.write_text("\n".join(lines[:400]) + "\n")
    return path


def write_garbage(folder: Path) -> Path:
    path = folder / "garbage.bvh"
    path.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    return path


@pytest.mark.parametrize("make_bad", [write_truncated, write_garbage], ids=["truncated", "garbage"])
def test_bad_file_is_reported_and_leaves_no_new_data(tmp_path, make_bad):
    import_clips("06_02.bvh")  # an existing library, armature and Action must stay as they are
    before = data_state()
    bad = make_bad(tmp_path)
    with pytest.raises(RuntimeError) as error:  # bpy.ops raises the operator's ERROR report
        import_clips(bad.name, directory=tmp_path)
    assert bad.name in str(error.value)
    assert import_ops.last_job.error is not None and bad.name in str(import_ops.last_job.error)
    assert data_state() == before
    assert not list(tmp_path.glob("*.courtside.json"))


def test_truncated_file_error_names_the_line(tmp_path):
    bad = write_truncated(tmp_path)
    with pytest.raises(RuntimeError, match=r"truncated\.bvh:\d+: the file declares 722 frames"):
        import_clips(bad.name, directory=tmp_path)


def test_batch_with_a_bad_file_imports_nothing_unless_told_to_skip(tmp_path):
    import_clips("06_02.bvh")
    before = data_state()
    shutil.copy(cmu("06_03.bvh"), tmp_path / "06_03.bvh")  # same skeleton: would reuse the armature
    bad = write_truncated(tmp_path)
    with pytest.raises(RuntimeError, match="truncated.bvh"):
        import_clips("06_03.bvh", bad.name, directory=tmp_path)
    assert data_state() == before and not list(tmp_path.glob("*.courtside.json"))

    assert import_clips("06_03.bvh", bad.name, directory=tmp_path, skip_bad_files=True) == {'FINISHED'}
    assert [c.name for c in bpy.context.scene.courtside.clips] == ["06_02", "06_03"]
    assert sorted(a.name for a in bpy.data.actions) == ["06_02", "06_03"]
    assert len(bpy.data.armatures) == 1
    assert any("truncated.bvh" in w for w in import_ops.last_job.warnings)
    assert [p.name for p in tmp_path.glob("*.courtside.json")] == ["06_03.courtside.json"]


def test_import_job_steps_with_progress_and_cancel_rolls_back():
    before = data_state()
    job = ImportJob(bpy.context, [cmu("06_02.bvh"), cmu("06_03.bvh")], write_sidecars=False)
    progress = []
    for _ in range(3):  # read, read, build the first clip
        assert not job.step(bpy.context)
        progress.append(job.progress)
    assert progress == sorted(progress) and 0 < progress[-1] < 1
    assert "building 06_03" in job.status
    assert len(bpy.data.actions) == 1 and len(bpy.context.scene.courtside.clips) == 1
    job.rollback(bpy.context)  # what ESC does
    assert data_state() == before

    job = ImportJob(bpy.context, [cmu("06_02.bvh"), cmu("06_03.bvh")], write_sidecars=False)
    steps = 1
    while not job.step(bpy.context):
        steps += 1
    assert steps == 5 and job.progress == 1.0 and len(bpy.context.scene.courtside.clips) == 2


# -- FBX ---------------------------------------------------------------------------------------------

def test_fbx_import_matches_the_bvh_clip(tmp_path):
    scene = bpy.context.scene
    scene.render.fps = 120  # so the FBX carries the clip's rate
    clip = load_clip(cmu("06_02.bvh"))
    bpy.ops.import_anim.bvh(filepath=str(cmu("06_02.bvh")), global_scale=clip.unit_scale,
                            rotate_mode='QUATERNION', frame_start=1)
    fbx = tmp_path / "dribble.fbx"
    # Baked every frame, without curve simplification (its default drops keys: ~5 mm off).
    assert bpy.ops.export_scene.fbx(filepath=str(fbx), object_types={'ARMATURE'}, add_leaf_bones=False,
                                    bake_anim=True, bake_anim_simplify_factor=0.0) == {'FINISHED'}
    bpy.ops.wm.read_factory_settings(use_empty=True)

    assert check_fbx(fbx) == 7400  # Blender's own exporter's files pass the structure check
    assert import_clips(fbx.name, directory=tmp_path) == {'FINISHED'}
    (entry,) = bpy.context.scene.courtside.clips
    assert (entry.name, entry.frames, entry.fps, entry.tpose_frame) == ("dribble", 721, 120.0, 0)
    assert [a.name for a in bpy.data.actions] == ["dribble"]  # the importer's Action was replaced
    assert entry.armature.animation_data.action == entry.action
    positions = world_joint_positions(entry.armature, clip.skeleton.names, range(1, entry.frames + 1))
    error = np.abs(positions - clip.world_positions()).max()
    assert error < TOLERANCE_M, f"{error * 1000:.4f} mm"  # measured 0.05 mm


def test_bad_fbx_is_reported_and_leaves_no_new_data(tmp_path):
    bad = tmp_path / "broken.fbx"
    bad.write_bytes(b"Kaydara FBX Binary  \x00" + bytes(200))
    before = data_state()
    with pytest.raises(RuntimeError, match="broken.fbx"):
        import_clips(bad.name, directory=tmp_path)
    assert data_state() == before


@pytest.mark.parametrize("junk", [
    MAGIC + struct.pack("<I", 7400) + bytes(range(256)) * 64,  # a binary header, then noise
    MAGIC + struct.pack("<I", 7400) + struct.pack("<IIIB", 0xFFFFFFF0, 1, 1, 4) + b"Objs" + bytes(64),
])
def test_junk_fbx_is_refused_before_blenders_importer(tmp_path, junk):
    """Blender's importer allocated gigabytes on these; the structure check names the damage first."""
    bad = tmp_path / "junk.fbx"
    bad.write_bytes(junk)
    before = data_state()
    with pytest.raises(RuntimeError, match=r"junk\.fbx: damaged FBX file"):
        import_clips(bad.name, directory=tmp_path)
    assert data_state() == before


# -- Registration --------------------------------------------------------------------------------------

def test_register_unregister_register_in_one_process():
    addon.unregister()
    assert not hasattr(bpy.types.Scene, "courtside")
    assert not hasattr(bpy.types, "COURTSIDE_OT_import_clips")
    assert not hasattr(bpy.types, "COURTSIDE_PT_clip_library")
    addon.register()
    assert hasattr(bpy.types, "COURTSIDE_PT_clip_library") and hasattr(bpy.types, "COURTSIDE_UL_clips")
    assert bpy.types.COURTSIDE_PT_clip_library.bl_category == "Courtside"
    assert import_clips("09_01.bvh") == {'FINISHED'}
    assert len(bpy.context.scene.courtside.clips) == 1


# -- The command line -----------------------------------------------------------------------------------

def run_command(*argv: str) -> int:
    parser = argparse.ArgumentParser()
    import_library.add_arguments(parser)
    return import_library.run(parser.parse_args(argv))


def test_command_imports_the_cmu_folder_and_prints_the_table(read_only_copy, capfd):
    assert run_command(str(read_only_copy)) == 0
    out, err = capfd.readouterr()
    assert "16 clips" in out and "06_13" in out and "4905" in out and "imported in" in out
    warnings = [line for line in err.splitlines() if line.strip()]
    assert len(warnings) == 1 and "sidecars not written" in warnings[0], err


def test_command_json_and_blend(tmp_path, capfd):
    blend = tmp_path / "library.blend"
    assert run_command(str(cmu("06_02.bvh")), str(cmu("06_03.bvh")), "--json", "--blend", str(blend)) == 0
    result = json.loads(capfd.readouterr().out)
    assert [c["frames"] for c in result["clips"]] == [721, 527] and result["seconds"] > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["library.blend"]  # no temporary left
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    library = bpy.context.scene.courtside
    assert [c.name for c in library.clips] == ["06_02", "06_03"]
    channelbags = [channels(c.action) for c in library.clips]
    assert [len(bag.fcurves) for bag in channelbags] == [127, 127]


def test_command_reports_a_bad_file_with_exit_code_1(tmp_path, capfd):
    bad = write_truncated(tmp_path)
    assert run_command(str(cmu("06_02.bvh")), str(bad)) == 1
    out, err = capfd.readouterr()
    assert "truncated.bvh" in err and "Traceback" not in err + out
    assert run_command(str(tmp_path / "missing.bvh")) == 1
    assert "missing.bvh: no such file" in capfd.readouterr().err


def test_joint_position_files_import_with_the_same_motion(tmp_path):
    """A ballplay npz (joint world positions, a tracked ball) imports like a BVH: the armature
    plays the positions back, and the tracked ball comes along."""
    from addon.core.positions import read_positions

    source = REPO_ROOT.parent / "shared" / "data" / "ballplay" / "run__013_018pickle_run_3.npz"
    assert source.is_file(), f"ballplay data missing at {source}"
    shutil.copy2(source, tmp_path / "run.npz")
    assert import_clips("run.npz", directory=tmp_path) == {'FINISHED'}
    (entry,) = bpy.context.scene.courtside.clips
    clip = load_clip(tmp_path / "run.npz")
    assert entry.frames == clip.frames and entry.fps == 60.0
    positions = world_joint_positions(entry.armature, clip.skeleton.names, range(1, entry.frames + 1))
    assert np.abs(positions - clip.world_positions()).max() < TOLERANCE_M
    raw = read_positions(tmp_path / "run.npz").positions
    offset = len(raw) - clip.frames  # a removed calibration frame, if any
    assert np.abs(positions - raw[offset:]).max() < 1e-3
