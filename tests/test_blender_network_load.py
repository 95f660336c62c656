"""Load Network with bad bundles, through the real operator: a named error, never a traceback, and
the scene's network exactly as it was (issue 10 E). Uses copies of the shipped default network."""
from __future__ import annotations

import io
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

import bpy  # noqa: E402

from addon.blender.data import network as network_data  # noqa: E402
from addon.core.bundle import METADATA_KEY, Bundle, array_json, json_array, load_bundle  # noqa: E402
from addon.core.errors import CourtsideError  # noqa: E402

from blender_fixtures import empty_scene, registered  # noqa: E402,F401

pytestmark = pytest.mark.blender

DEFAULT = REPO_ROOT / "presets" / "models" / "default.npz"
FIELDS = ("filepath", "name", "is_default", "experts", "hidden", "inputs", "outputs", "gating_inputs", "bones",
          "clips", "dataset_hash", "dataset_rows", "size_mb", "dtype", "has_control_model")


def shown(scene) -> dict:
    network = scene.courtside.network
    return {key: getattr(network, key) for key in FIELDS}


def variant(tmp_path: Path, name: str, change_meta=None, change_arrays=None, raw: bytes | None = None) -> Path:
    path = tmp_path / name
    if raw is not None:
        path.write_bytes(raw)
        return path
    with np.load(DEFAULT, allow_pickle=False) as npz:
        arrays = {key: npz[key] for key in npz.files}
    meta = array_json(arrays.pop(METADATA_KEY))
    if change_meta:
        change_meta(meta)
    if change_arrays:
        change_arrays(arrays)
    with open(path, "wb") as f:
        np.savez(f, **arrays, **{METADATA_KEY: json_array(meta)})
    return path


def _rows(meta):
    meta["dataset"]["rows"] = "x"


def _names(meta):
    meta["skeleton"]["names"] = "Hips"


def _deep(meta):
    meta["config"] = json.loads("[" * 60 + "]" * 60)


def _bool(arrays):
    arrays["motion.0.weight"] = arrays["motion.0.weight"] > 0


def _bias(arrays):
    arrays["control.encoder.0.bias"] = arrays["control.encoder.0.bias"][:-1]


BAD = [
    ("rows.npz", dict(change_meta=_rows), "dataset.rows"),
    ("names.npz", dict(change_meta=_names), "skeleton.names"),
    ("deep.npz", dict(change_meta=_deep), "nested 61 deep"),
    ("bool.npz", dict(change_arrays=_bool), "motion.0.weight"),
    ("bias.npz", dict(change_arrays=_bias), "control.encoder.0.bias"),
]


@pytest.fixture()
def loaded(tmp_path):
    good = tmp_path / "good.npz"
    shutil.copy2(DEFAULT, good)
    network_data.clear_cache()
    assert bpy.ops.courtside.load_network(filepath=str(good)) == {'FINISHED'}
    before = shown(bpy.context.scene)
    assert before["filepath"] == str(good) and before["experts"] == 8 and before["dataset_rows"] > 0
    return before


@pytest.mark.parametrize("name, how, field", BAD, ids=[b[0] for b in BAD])
def test_a_bad_bundle_is_a_named_error_and_changes_nothing(loaded, tmp_path, name, how, field):
    bad = variant(tmp_path, name, **how)
    with pytest.raises(RuntimeError) as error:
        bpy.ops.courtside.load_network(filepath=str(bad))
    message = str(error.value)
    assert name in message and field in message, message
    assert "Traceback" not in message and "Location" not in message  # the operator's report, not Blender's
    assert shown(bpy.context.scene) == loaded


def _npy() -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.zeros((4, 3), np.float32))
    return buffer.getvalue()


@pytest.mark.parametrize("name, data, words", [
    ("renamed.npz", _npy(), "single .npy array"),
    ("junk.npz", b"PK\x03\x04 not really a zip", "not a readable model bundle"),
])
def test_files_that_are_no_bundle(loaded, tmp_path, name, data, words):
    bad = variant(tmp_path, name, raw=data)
    with pytest.raises(RuntimeError, match=words) as error:
        bpy.ops.courtside.load_network(filepath=str(bad))
    assert "Traceback" not in str(error.value)
    assert shown(bpy.context.scene) == loaded


def test_a_field_that_cannot_be_set_sets_none(loaded, tmp_path):
    """Below the bundle checks: should a value still not fit a property, every field goes back."""
    bundle = load_bundle(DEFAULT)
    meta = json.loads(json.dumps(bundle.metadata))
    meta["dataset"]["rows"] = 2 ** 40  # beyond an IntProperty (the bundle check refuses it on load)
    other = Bundle(tmp_path / "other.npz", bundle.weights, meta, bundle.layout, bundle.stored_dtype)
    with pytest.raises(CourtsideError, match="other.npz: the network cannot be shown"):
        network_data.store_network(bpy.context.scene.courtside.network, other)
    assert shown(bpy.context.scene) == loaded
