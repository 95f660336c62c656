"""Export USD with its default "all takes" after an ordinary session: a baked CMU clip (120 fps) and a
synthesis take (30 fps) on one armature go out at one rate, and the report says what was resampled;
an existing file is refused with what to do in the UI.

Checked against Blender itself: at the scene's rate (120 fps) every time sample of the upsampled
synthesis is what Blender plays at that scene frame (its F-curves between the 30 fps keys), and at
the lowest rate (30 fps) every sample of the clip is Blender's pose at every fourth scene frame.
USD needs Blender's own pxr (never usd-core beside it), so the session runs in a fresh bpy process.
"""
from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.blender

from blender_fixtures import library  # noqa: E402,F401

SCRIPT = """
import json, sys
sys.path[:0] = [{pxr_site!r}, {repo!r}]
import bpy
import numpy as np
import addon
addon.register()
from pathlib import Path
from addon.blender.data import control_rig, takes as take_data
from addon.core.control_curves import load_control_preset
from addon.exporters.usd_skel import read_usd_world_positions
from pxr import Usd

folder = Path({folder!r})
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
bpy.ops.courtside.import_clips(files=[{{"name": "06_02.bvh"}}], directory={library!r} + "/")
arm = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
bpy.context.view_layer.objects.active = arm
out = {{"scene_fps": scene.render.fps / scene.render.fps_base}}
out["bake_clip"] = sorted(bpy.ops.courtside.bake_clip())
rig = control_rig.new_control_rig(bpy.context)
control_rig.key_preset(rig, load_control_preset("dribble_forward"), scene.frame_start, control_rig.scene_fps(scene))
arm.courtside_live.rig = rig
bpy.context.view_layer.objects.active = arm
scene.courtside_bake.seconds = 2.0
out["bake_synthesis"] = sorted(bpy.ops.courtside.bake_synthesis())
out["takes"] = {{t.name: [t.fps, t.frames] for t in take_data.baked_takes(scene, arm)}}
strips = {{str(s.action.get(take_data.TAKE_KEY)): (s.frame_start, s.frame_end) for s in take_data.baked_strips(arm)}}
out["strips"] = strips
names = json.loads(take_data.baked_strips(arm)[0].action[take_data.JOINTS_KEY])

def blender_world(frame):
    scene.frame_set(int(frame))
    world = arm.matrix_world
    return [list(world @ arm.pose.bones[n].head) for n in names]

def read(path):
    stage = Usd.Stage.Open(str(path))
    # Variant names are USD identifiers: '06_02' is the variant '_06_02'.
    return stage.GetTimeCodesPerSecond(), {{k.lstrip("_"): v.tolist() for k, v in read_usd_world_positions(path).items()}}

# 1. The default: all takes at the scene's rate (120 fps).
out["scene_export"] = sorted(bpy.ops.courtside.export_usd(filepath=str(folder / "scene_rate.usda")))
fps, variants = read(folder / "scene_rate.usda")
out["scene_rate"] = fps
out["scene_frames"] = {{k: len(v) for k, v in variants.items()}}
start, end = strips["dribble_forward"]
frames = range(int(start), int(end) + 1)
out["synthesis_vs_blender"] = float(np.abs(np.array(variants["dribble_forward"])
                                           - np.array([blender_world(f) for f in frames])).max())
start, end = strips["06_02"]
picked = range(0, int(end - start) + 1, 10)
out["clip_vs_blender_120"] = float(np.abs(np.array(variants["06_02"])[list(picked)]
                                          - np.array([blender_world(start + k) for k in picked])).max())

# 2. All takes at the lowest take rate (30 fps): the clip is downsampled, every fourth frame.
out["lowest_export"] = sorted(bpy.ops.courtside.export_usd(filepath=str(folder / "lowest.usda"), rate='LOWEST'))
fps, variants = read(folder / "lowest.usda")
out["lowest_rate"] = fps
out["lowest_frames"] = {{k: len(v) for k, v in variants.items()}}
clip = np.array(variants["06_02"])
out["clip_vs_blender_30"] = float(np.abs(clip - np.array([blender_world(start + 4 * k)
                                                          for k in range(len(clip))])).max())

# 3. An existing file: the UI says what to do in the UI, not which keyword to pass.
def refused(op, **kw):
    try:
        op(**kw)
        return "no error"
    except RuntimeError as error:
        return str(error)
out["usd_exists"] = refused(bpy.ops.courtside.export_usd, filepath=str(folder / "lowest.usda"))
(folder / "bones.exr").write_bytes(b"")
out["exr_exists"] = refused(bpy.ops.courtside.export_exr, filepath=str(folder / "bones.exr"), take="06_02")
print("RESULT " + json.dumps(out))
from courtside.blender_session import leave; leave(0)  # bpy 4.2 / 4.5 cannot exit by themselves
"""


def test_all_takes_of_mixed_rates_export_at_one_rate_and_play_like_blender(tmp_path, library):
    bpy_dir = Path(importlib.util.find_spec("bpy").origin).parent
    sites = sorted(bpy_dir.glob("*/python/lib/python3*/site-packages/pxr"))
    if not sites and (bpy_dir / "4.2").is_dir():
        pytest.skip("the bpy 4.2 wheel ships no pxr module (4.5 and 5.0 do)")
    assert sites, f"no pxr inside the bpy module at {bpy_dir}"
    script = SCRIPT.format(pxr_site=str(sites[0].parent), repo=str(REPO_ROOT), folder=str(tmp_path),
                           library=str(library))
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=600)  # a hang guard only
    lines = [line for line in run.stdout.splitlines() if line.startswith("RESULT ")]
    assert lines, run.stderr[-3000:] + run.stdout[-2000:]
    out = json.loads(lines[-1][len("RESULT "):])
    print(json.dumps(out, indent=1))
    assert out["scene_fps"] == 120.0
    assert out["bake_clip"] == ["FINISHED"] and out["bake_synthesis"] == ["FINISHED"]
    clip_frames = out["takes"]["06_02"][1]
    assert out["takes"] == {"06_02": [120.0, clip_frames], "dribble_forward": [30.0, 60]}

    assert out["scene_export"] == ["FINISHED"] and out["scene_rate"] == 120.0
    assert out["scene_frames"] == {"06_02": clip_frames, "dribble_forward": 59 * 4 + 1}
    # slerp here, Blender's linear quaternion keys there: 4 um on the network's own motion, 0.19 mm since
    # the runtime's hand IK turns the arms faster between 30 Hz keys (the gap grows with the turn per key)
    assert out["synthesis_vs_blender"] < 5e-4, out
    assert out["clip_vs_blender_120"] < 1e-4, out
    assert "resampled dribble_forward from 30 to 120 fps" in run.stdout + run.stderr

    assert out["lowest_export"] == ["FINISHED"] and out["lowest_rate"] == 30.0
    assert out["lowest_frames"] == {"06_02": (clip_frames - 1) // 4 + 1, "dribble_forward": 60}
    assert out["clip_vs_blender_30"] < 1e-4, out
    assert "resampled 06_02 from 120 to 30 fps" in run.stdout + run.stderr

    for what in ("usd_exists", "exr_exists"):
        assert "the file exists; tick Overwrite" in out[what] and "overwrite=True" not in out[what], out[what]
