"""The USD take reader (addon.exporters.usd_skel.read_usd_take, what `courtside retarget --take FILE.usd`
reads) against the takes written by write_usd: joints, rest, animation, signals and ball back within float32
rounding, in Z up from a Y-up file too; its forward kinematics against UsdSkel's own evaluation; several
takes in one file picked by variant, and what it refuses."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("pxr")

from addon.core import quat  # noqa: E402
from addon.core.errors import CourtsideError  # noqa: E402
from addon.exporters.usd_skel import read_usd_take, read_usd_world_positions, write_usd  # noqa: E402


@pytest.fixture(scope="module")
def take():
    """Two seconds of the showcase (contacts, phases, labels, a ball), the ball unknown for a while."""
    from addon.core.bundle import load_bundle
    from addon.core.control_curves import load_control_preset
    from addon.core.presets import shipped_folder
    from addon.core.runtime.rig import skeleton_for_bundle
    from addon.core.synthesis import synthesize

    bundle = load_bundle(shipped_folder("models") / "default.npz")
    out = synthesize(bundle, load_control_preset("showcase"), 2.0, None, skeleton_for_bundle(bundle)).take
    ball = out.ball.copy()
    ball[10:20] = np.nan
    return replace(out, ball=ball)


def _same(read, take):
    assert read.skeleton.names == take.skeleton.names
    np.testing.assert_array_equal(read.skeleton.parents, take.skeleton.parents)
    np.testing.assert_allclose(read.skeleton.offsets, take.skeleton.offsets, atol=1e-9)
    assert read.frames == take.frames and read.fps == take.fps
    assert quat.angle_between(read.rotations, take.rotations).max() < 1e-6  # float32 quaternions
    np.testing.assert_allclose(read.translations, take.translations, atol=1e-5)  # float32 metres
    for name, values in take.signals().items():
        np.testing.assert_allclose(read.signals()[name], values, atol=1e-6, err_msg=name)
    np.testing.assert_array_equal(np.isnan(read.ball), np.isnan(take.ball))
    np.testing.assert_allclose(read.ball[np.isfinite(take.ball)], take.ball[np.isfinite(take.ball)], atol=1e-5)


@pytest.mark.parametrize("up_axis", ["Z", "Y"])
def test_a_written_take_reads_back(take, tmp_path, up_axis):
    path = write_usd(tmp_path / "show.usda", [take], up_axis=up_axis)
    read = read_usd_take(path)
    assert read.name == take.name
    assert take.contacts is not None and take.phases is not None and take.labels is not None
    _same(read, take)
    # Its forward kinematics against USD's own skeleton evaluation (another read path).
    usd = next(iter(read_usd_world_positions(path).values()))
    np.testing.assert_allclose(read.world()[1], usd, atol=1e-5)


def test_several_takes_are_picked_by_variant(take, tmp_path):
    other = replace(take, name="second", rotations=take.rotations[::-1].copy(), translations=take.translations[::-1].copy())
    path = write_usd(tmp_path / "two.usdc", [take, other])
    _same(read_usd_take(path, "second"), other)
    _same(read_usd_take(path, take.name), take)
    with pytest.raises(CourtsideError, match="several takes; pick one by its variant .*second"):
        read_usd_take(path)
    with pytest.raises(CourtsideError, match="no take 'third'"):
        read_usd_take(path, "third")


def test_what_is_not_a_courtside_take_is_refused(tmp_path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(tmp_path / "cube.usda"))
    stage.SetDefaultPrim(UsdGeom.Cube.Define(stage, "/Cube").GetPrim())
    stage.GetRootLayer().Save()
    with pytest.raises(CourtsideError, match="not a SkelRoot"):
        read_usd_take(tmp_path / "cube.usda")
    with pytest.raises(CourtsideError, match="no such USD file"):
        read_usd_take(tmp_path / "missing.usda")
