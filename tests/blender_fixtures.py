"""Fixtures shared by the Blender test modules that drive a CMU armature: import them by name
(`from blender_fixtures import registered, library, bundle, armature`) and pytest uses them there.

`registered` (autouse once imported) registers the add-on once per process; `empty_scene`
(autouse once imported) starts every test from an empty factory scene; `library` is a tmp
folder with a copy of 06_02 (never the read-only ../shared); `armature` starts from an empty scene
and imports that clip with the add-on's own operator, the armature active.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import bpy
import pytest

import addon
from addon.blender.data import network as network_data

CLIP = "06_02.bvh"


@pytest.fixture(scope="module", autouse=True)
def registered():
    if not hasattr(bpy.types.Scene, "courtside"):
        addon.register()
    yield


@pytest.fixture(autouse=True)
def empty_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield bpy.context.scene


@pytest.fixture(scope="module")
def library(tmp_path_factory, cmu) -> Path:
    folder = tmp_path_factory.mktemp("cmu_library")
    shutil.copy2(cmu / CLIP, folder / CLIP)
    return folder


@pytest.fixture(scope="module")
def bundle():
    return network_data.load_network(network_data.default_network_path())


@pytest.fixture()
def armature(library):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.ops.courtside.import_clips(files=[{"name": CLIP}], directory=f"{library}/") == {'FINISHED'}
    obj = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
    assert obj.animation_data.action is not None
    bpy.context.view_layer.objects.active = obj
    return obj
