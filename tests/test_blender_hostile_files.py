"""The Blender import operator reads hostile files through the same core reader as `courtside
inspect`: the same named error (or the same clip), nothing left in the scene after a refusal."""
from __future__ import annotations

import re
import shutil

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from addon.blender.ops import import_ops  # noqa: E402
from addon.core.errors import CourtsideError  # noqa: E402
from addon.core.library import load_clip  # noqa: E402

from blender_fixtures import empty_scene, registered  # noqa: E402,F401
from test_bvh_limits import variant  # noqa: E402

HEAD = '{"format": "courtside-sidecar", "version": 1, '


def _import(path):
    return bpy.ops.courtside.import_clips(files=[{"name": path.name}], directory=f"{path.parent}/")


def _core_error(path) -> str:
    with pytest.raises(CourtsideError) as info:
        load_clip(path)
    return str(info.value)


@pytest.mark.parametrize("kind", ["value_1e300", "offset_1e300", "frame_time_1e-9", "frame_time_2"])
def test_operator_gives_the_core_error(tmp_path, cmu, kind):
    path = tmp_path / f"{kind}.bvh"
    path.write_bytes(variant(cmu, kind))
    expected = _core_error(path)
    with pytest.raises(RuntimeError, match=re.escape(expected)):
        _import(path)
    assert import_ops.last_job.error is not None and str(import_ops.last_job.error) == expected
    assert not bpy.data.objects and not bpy.data.actions and not bpy.context.scene.courtside.clips


def test_operator_reads_crlf_and_tabs_like_the_core(tmp_path, cmu):
    path = tmp_path / "crlf_tab.bvh"
    path.write_bytes(variant(cmu, "crlf_tab"))
    assert _import(path) == {'FINISHED'}
    entry = bpy.context.scene.courtside.clips[0]
    assert entry.frames == load_clip(cmu / "06_02.bvh").frames == load_clip(path).frames


@pytest.mark.parametrize("field_text,field", [('"unit_scale": NaN', "unit_scale"), ('"unit_scale": 1e308', "unit_scale"),
                                              ('"ball": "x"', "ball"), ('"labels": "x"', "labels")])
def test_operator_refuses_a_bad_sidecar_and_keeps_it(tmp_path, cmu, field_text, field):
    shutil.copy2(cmu / "09_01.bvh", tmp_path / "09_01.bvh")
    side = tmp_path / "09_01.courtside.json"
    side.write_text(HEAD + field_text + "}")
    before = side.read_bytes()
    with pytest.raises(RuntimeError, match=f'field "{field}"'):
        _import(tmp_path / "09_01.bvh")
    assert side.read_bytes() == before
    assert not bpy.data.objects and not bpy.data.actions
    assert all(np.isfinite(o.location).all() for o in bpy.data.objects)
