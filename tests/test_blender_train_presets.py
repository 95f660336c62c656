"""The Train panel's presets: choosing one fills the settings, the trainer gets `--preset`, and the
panel shows the time estimate before a run starts (no run here: tests/test_blender_training.py
trains)."""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

import bpy  # noqa: E402

from addon.blender.ops import train_ops  # noqa: E402
from addon.blender.ui import network_panels  # noqa: E402
from addon.core.train_presets import PRESETS, describe_estimate, estimate_seconds, rows_for  # noqa: E402

from blender_fixtures import registered  # noqa: E402,F401
from test_blender_training import draw  # noqa: E402

pytestmark = pytest.mark.blender


@pytest.fixture(autouse=True)
def empty_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield bpy.context.scene


def test_presets_fill_the_settings_and_the_panel_shows_the_estimate(tmp_path, cmu):
    library = tmp_path / "library"
    library.mkdir()
    for name in ("06_02.bvh", "06_06.bvh"):
        shutil.copy2(cmu / name, library / name)
    assert bpy.ops.courtside.import_clips(files=[{"name": "06_02.bvh"}, {"name": "06_06.bvh"}],
                                          directory=f"{library}/") == {'FINISHED'}
    scene = bpy.context.scene
    settings = scene.courtside.training
    assert settings.preset == 'FULL' and settings.epochs == PRESETS["full"]["epochs"]
    settings.preset = 'QUICK'
    quick = PRESETS["quick"]
    assert (settings.epochs, settings.control_epochs, settings.experts, settings.hidden, settings.float16) == \
        (quick["epochs"], quick["control_epochs"], quick["experts"], quick["hidden"][0], True)
    seconds, rows = train_ops.estimate(scene)
    clips_s = sum(entry.duration for entry in scene.courtside.clips)
    assert rows == rows_for(clips_s) and 1000 < rows < 1300  # 06_02 + 06_06: 9.4 s of mocap x 120 rows a second
    assert seconds == pytest.approx(estimate_seconds(dict(quick), rows))
    record = draw(network_panels.COURTSIDE_PT_network_training)
    assert "preset" in record["props"]
    assert f"Estimated time: {describe_estimate(seconds)} ({rows} frames, CPU)" in record["labels"]

    session = train_ops.session_for_scene(bpy.context, run_folder_override=str(tmp_path / "run"))
    args = session.arguments()
    assert "--preset" in args and "quick" in args
    assert "--balance-share" not in args  # 0: the reference's drawing, no flag
    settings.balance_share = 0.12  # rare motion drawn more often: on the command line, more steps estimated
    args = train_ops.session_for_scene(bpy.context, run_folder_override=str(tmp_path / "run")).arguments()
    assert args[args.index("--balance-share") + 1] == "0.12"
    assert "balance_share" in draw(network_panels.COURTSIDE_PT_network_training)["props"]
    assert train_ops.estimate(scene)[0] == pytest.approx(estimate_seconds(dict(quick, balance_share=0.12), rows))
    assert train_ops.estimate(scene)[0] > seconds
    settings.balance_share = 0.0
    settings.preset = 'DEFAULT'
    assert settings.hidden == 256 and settings.epochs == 30
    assert train_ops.estimate(scene)[0] > seconds
    settings.preset = 'CUSTOM'  # keeps what is there, and no --preset
    assert settings.hidden == 256
    assert "--preset" not in train_ops.session_for_scene(bpy.context, run_folder_override=str(tmp_path / "r")).extra_args
