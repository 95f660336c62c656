"""`courtside demo` and `courtside bake`, run as a user runs them (subprocesses), outputs read back
with independent readers: usd-core's UsdSkel, OpenEXR, Blender's own .blend and PNG loaders."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from addon.core.bundle import load_bundle
from addon.core.control_curves import load_control_preset
from addon.core.styles import get_style
from addon.core.synthesis import synthesize
from addon.exporters.exr_texture import read_bone_texture
from addon.exporters.usd_skel import read_usd_world_positions, validate_usd

REPO = Path(__file__).resolve().parents[1]
MODEL = REPO / "presets" / "models" / "default.npz"


def courtside(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "courtside", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=600)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    result = courtside("demo", "--out", out)
    assert result.returncode == 0, result.stderr + result.stdout
    return out, result.stdout


@pytest.mark.blender
@pytest.mark.slow
def test_demo_writes_every_output_and_they_read_back(demo):
    out, stdout = demo
    names = sorted(p.name for p in out.iterdir())
    assert names == ["showcase.blend", "showcase.exr", "showcase.usda", "showcase_contact_sheet.png"], names
    assert f"output folder: {out.resolve()}" in stdout
    # the motion in the files is the shipped preset run by the shipped network in the shipped style
    take = synthesize(load_bundle(MODEL), load_control_preset("showcase"), 14.0, get_style("subtle")).take
    assert take.duration >= 10.0
    world = take.world()[1]
    usd = read_usd_world_positions(out / "showcase.usda")
    assert list(usd) == ["showcase"]
    assert np.abs(usd["showcase"] - world).max() < 1e-4
    assert validate_usd(out / "showcase.usda") == []
    texture = read_bone_texture(out / "showcase.exr")
    assert list(texture.names) == list(take.skeleton.names)
    assert np.array_equal(texture.positions, world.astype(np.float32))
    assert re.search(r"\d+x faster than real time", stdout)  # measured in benchmarks/bench_demo.py


@pytest.mark.blender
@pytest.mark.slow
def test_demo_blend_and_contact_sheet_open_in_blender(demo):
    out, _ = demo
    script = f"""
import bpy, numpy as np, json
bpy.ops.wm.open_mainfile(filepath={str(out / 'showcase.blend')!r})
arm = bpy.data.objects['Player']
track = arm.animation_data.nla_tracks['Courtside']
img = bpy.data.images.load({str(out / 'showcase_contact_sheet.png')!r})
px = np.empty(img.size[0] * img.size[1] * 4, dtype=np.float32)
img.pixels.foreach_get(px)
px = px.reshape(img.size[1], img.size[0], 4)
print('RESULT', json.dumps({{'strips': [s.name for s in track.strips], 'size': list(img.size),
      'std': float(px[..., :3].std()), 'props': sorted(k for k in arm.keys() if k.startswith('courtside_contact'))}}))
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    line = next(l for l in result.stdout.splitlines() if l.startswith("RESULT "))
    import json
    got = json.loads(line[7:])
    assert got["strips"] == ["showcase"]
    assert got["size"][0] >= 1000 and got["size"][1] >= 600
    assert got["std"] > 0.05  # a picture, not a blank sheet
    assert len(got["props"]) == 5


def test_bake_presets_times_seeds(tmp_path):
    result = courtside("bake", "--controls", "dribble_forward", "turn", "--seeds", "1", "2", "--seconds", "2",
                       "--out", tmp_path / "usd", "--quiet")
    assert result.returncode == 0, result.stderr
    files = sorted(p.name for p in (tmp_path / "usd").iterdir())
    assert files == ["dribble_forward_seed1.usda", "dribble_forward_seed2.usda", "turn_seed1.usda", "turn_seed2.usda"]
    a = read_usd_world_positions(tmp_path / "usd" / "dribble_forward_seed1.usda")["dribble_forward_seed1"]
    b = read_usd_world_positions(tmp_path / "usd" / "dribble_forward_seed2.usda")["dribble_forward_seed2"]
    assert a.shape == b.shape == (60, a.shape[1], 3)
    assert np.abs(a - b).max() > 1e-3  # another seed, another style of motion
    # the same seed again: the same motion; an existing file without --overwrite is refused
    again = courtside("bake", "--controls", "dribble_forward", "--seeds", "1", "--seconds", "2",
                      "--out", tmp_path / "usd", "--quiet")
    assert again.returncode == 1 and "exists; pass --overwrite" in again.stderr
    assert "dribble_forward_seed1.usda" in again.stderr


def test_bake_single_file_holds_every_take_as_a_variant(tmp_path):
    single = tmp_path / "all.usdc"
    result = courtside("bake", "--controls", "stop", "shot", "--seeds", "0", "--seconds", "1.5",
                       "--single", single, "--quiet")
    assert result.returncode == 0, result.stderr
    takes = read_usd_world_positions(single)
    assert sorted(takes) == ["shot_seed0", "stop_seed0"]
    assert validate_usd(single) == []
    assert not list(tmp_path.glob(".*tmp*"))


def test_bake_errors_are_clear(tmp_path):
    result = courtside("bake", "--controls", "no_such_preset", "--out", tmp_path, "--quiet")
    assert result.returncode == 1 and "no_such_preset" in result.stderr
    blocker = tmp_path / "file"
    blocker.write_text("x")
    result = courtside("bake", "--controls", "stop", "--seconds", "1", "--out", blocker / "sub", "--quiet")
    assert result.returncode == 1 and str(blocker) in result.stderr
    assert "Traceback" not in result.stderr


def test_demo_refuses_to_replace_files_in_a_folder_it_was_given(tmp_path):
    (tmp_path / "showcase.usda").write_text("mine")
    result = courtside("demo", "--out", tmp_path, "--no-render")
    assert result.returncode == 1
    assert f"{tmp_path / 'showcase.usda'}: exists; pass --overwrite" in result.stderr
    assert (tmp_path / "showcase.usda").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["showcase.usda"]
