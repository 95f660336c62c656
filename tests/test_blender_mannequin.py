"""The mannequin in Blender: Blender's Armature modifier deforms it as linear-blend skinning says, and
Export USD binds it (or the armature's own meshes, or none), skinned by USD like Blender deforms it.

USD inside Blender needs Blender's own pxr, so the Blender side runs in a fresh bpy process; the
file is read back here with usd-core (UsdSkel's own skinning)."""
from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFORM_M = 1e-5  # Blender deforms in float32
USD_M = 1e-4

SCRIPT = """
import json, sys
sys.path[:0] = [{pxr_site!r}, {repo!r}]
import bpy  # Blender's own pxr comes first on the path, as inside Blender
import numpy as np
import addon
addon.register()
from pathlib import Path
from addon.blender.data.mesh import MANNEQUIN_KEY, mannequin_object
from addon.blender.jobs import bake
from addon.core.library import load_clip
from addon.core.take import Take
folder = Path({folder!r})
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.courtside.import_clips(files=[{{"name": "06_02.bvh"}}], directory={library!r} + "/")
arm = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
bpy.context.view_layer.objects.active = arm
clip = load_clip({bvh!r})
take = Take("first", clip.skeleton, clip.rotations, clip.translations, clip.fps).with_frames(slice(0, 40))
bake.bake_take(bpy.context.scene, arm, take, frame_start=1)
out = {{}}
try:
    bpy.ops.courtside.export_usd(filepath=str(folder / "none_yet.usda"), mesh='ARMATURE')
except RuntimeError as error:
    out["no_mesh"] = str(error)
body = mannequin_object(arm)
out["same_body"] = mannequin_object(arm) == body
FRAME = 31
bpy.context.scene.frame_set(FRAME)
depsgraph = bpy.context.evaluated_depsgraph_get()
evaluated = body.evaluated_get(depsgraph).to_mesh()
deformed = np.array([v.co for v in evaluated.vertices])
rest = np.array([v.co for v in body.data.vertices])
groups = [g.name for g in body.vertex_groups]
pose = np.array([np.array(arm.pose.bones[n].matrix) for n in groups])
bind = np.array([np.array(arm.data.bones[n].matrix_local) for n in groups])
skin = pose @ np.linalg.inv(bind)
expected, counts, sums = np.zeros_like(rest), [], []
for v, vertex in enumerate(body.data.vertices):
    counts.append(len(vertex.groups))
    sums.append(sum(g.weight for g in vertex.groups))
    for g in vertex.groups:
        expected[v] += g.weight * (skin[g.group, :3, :3] @ rest[v] + skin[g.group, :3, 3])
out["deform_error"] = float(np.abs(deformed - expected).max())
out["moved"] = float(np.abs(deformed - rest).max())
out["influences"] = max(counts)
out["weight_sum"] = [min(sums), max(sums)]
out["points"] = len(rest)
np.save(folder / "deformed.npy", deformed)
out["mannequin"] = list(bpy.ops.courtside.export_usd(filepath=str(folder / "mannequin.usda"), mesh='MANNEQUIN'))
out["none"] = list(bpy.ops.courtside.export_usd(filepath=str(folder / "none.usda"), mesh='NONE'))
user = body.copy()  # the user's own character: a mesh the armature deforms, not the generated body
user.data = body.data.copy()
del user[MANNEQUIN_KEY]
user.name = "Hero"
bpy.context.scene.collection.objects.link(user)
out["armature"] = list(bpy.ops.courtside.export_usd(filepath=str(folder / "hero.usdc"), mesh='ARMATURE', up_axis='Y'))
print("RESULT " + json.dumps(out))
from courtside.blender_session import leave; leave(0)  # bpy 4.2 / 4.5 cannot exit by themselves
"""


@pytest.mark.blender
def test_mannequin_deforms_in_blender_and_exports_to_usd(tmp_path, cmu):
    bpy_dir = Path(importlib.util.find_spec("bpy").origin).parent
    sites = sorted(bpy_dir.glob("*/python/lib/python3*/site-packages/pxr"))
    if not sites:
        pytest.skip("this bpy wheel ships no pxr module (4.5 and 5.0 do)")
    library = tmp_path / "library"
    library.mkdir()
    (library / "06_02.bvh").write_bytes((cmu / "06_02.bvh").read_bytes())
    script = SCRIPT.format(pxr_site=str(sites[0].parent), repo=str(REPO_ROOT), folder=str(tmp_path),
                           library=str(library), bvh=str(cmu / "06_02.bvh"))
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    lines = [line for line in run.stdout.splitlines() if line.startswith("RESULT ")]
    assert lines, run.stderr[-3000:] + run.stdout[-2000:]
    out = json.loads(lines[-1][len("RESULT "):])
    assert "deforms no mesh" in out["no_mesh"] and out["same_body"]
    assert out["deform_error"] < DEFORM_M and out["moved"] > 0.1
    assert out["influences"] <= 4 and abs(out["weight_sum"][0] - 1) < 1e-6 and abs(out["weight_sum"][1] - 1) < 1e-6
    assert out["mannequin"] == out["none"] == out["armature"] == ["FINISHED"]

    from pxr import Usd

    from addon.exporters.usd_mesh import read_usd_skinned_points
    from addon.exporters.usd_skel import validate_usd

    for name in ("mannequin.usda", "none.usda", "hero.usdc"):
        assert validate_usd(tmp_path / name) == [], name
    assert not Usd.Stage.Open(str(tmp_path / "none.usda")).GetPrimAtPath("/Character/Body")
    # USD skins the user's mesh (a Y-up file) at clip frame 30 as Blender deforms it at frame 31.
    blender = np.load(tmp_path / "deformed.npy")
    for name in ("mannequin.usda", "hero.usdc"):
        usd = read_usd_skinned_points(tmp_path / name)
        assert usd.shape == (40, out["points"], 3)
        error = np.abs(usd[30] - blender).max()
        assert error < USD_M, f"{name}: USD skinning differs from Blender's deform by {error * 1e3:.4f} mm"
