"""Malformed model bundles: every one is a named CourtsideError, through `load_bundle` and through
`courtside synthesize --model`, and the shipped default still loads.

The table is built here from a copy of presets/models/default.npz in tmp_path: each array missing,
real-float dtypes replaced (bool, complex, string, integer, object), wrong shapes, NaN / inf / huge
values, broken files (truncated, a bare .npy renamed, junk in the zip, a header declaring 3.6 TiB)
and broken metadata (missing, wrong types, nested deep, huge). Each case names the array or field
its error must mention, so a message that only says "corrupt" fails the test.
"""
from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from addon.core.bundle import METADATA_KEY, MAX_METADATA_DEPTH, array_json, json_array, json_depth, load_bundle
from addon.core.errors import CourtsideError

REPO = Path(__file__).resolve().parents[1]
DEFAULT = REPO / "presets" / "models" / "default.npz"


@pytest.fixture(scope="module")
def parts():
    """(arrays as stored, metadata) of the shipped default network."""
    with np.load(DEFAULT, allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    return arrays, array_json(arrays.pop(METADATA_KEY))


def write(path: Path, arrays: dict, meta) -> Path:
    """An .npz as numpy writes one, with `meta` as given (a dict, raw bytes, or None: no metadata)."""
    members = dict(arrays)
    if isinstance(meta, (bytes, bytearray)):
        members[METADATA_KEY] = np.frombuffer(bytes(meta), dtype=np.uint8)
    elif meta is not None:
        members[METADATA_KEY] = json_array(meta)
    with open(path, "wb") as f:
        np.savez(f, **members)
    return path


def npy_bytes(array=None, header=None, version=(1, 0)) -> bytes:
    buffer = io.BytesIO()
    if header is None:
        np.lib.format.write_array(buffer, array, version=version, allow_pickle=True)
    else:  # a header only, declaring whatever it is told to
        np.lib.format.write_array_header_1_0(buffer, header)
        buffer.write(b"\0" * 64)
    return buffer.getvalue()


def rezip(path: Path, source: Path, extra=(), replace=None) -> Path:
    """A copy of the zip `source` with members added (name, bytes) or one member's bytes replaced."""
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(path, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if replace and info.filename == replace[0]:
                data = replace[1]
            zout.writestr(info, data)
        for name, data in extra:
            zout.writestr(name, data)
    return path


class _Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


# -- the table: (case id, what the message must name, builder(path, arrays, meta, tmp) -> path) ----------

def _changed(name, value):
    def build(path, arrays, meta, tmp):
        return write(path, dict(arrays, **{name: value(arrays[name])}), meta)
    return build


def _missing(name):
    def build(path, arrays, meta, tmp):
        return write(path, {k: v for k, v in arrays.items() if k != name}, meta)
    return build


def _meta(change):
    def build(path, arrays, meta, tmp):
        meta = json.loads(json.dumps(meta))
        change(meta)
        return write(path, arrays, meta)
    return build


def _raw_meta(data: bytes):
    return lambda path, arrays, meta, tmp: write(path, arrays, data)


def _set(keys, value):
    def change(meta):
        target = meta
        for key in keys[:-1]:
            target = target[key]
        target[keys[-1]] = value
    return change


def _deep(depth):
    return ("[" * depth + "]" * depth).encode()


def _array_names():
    with np.load(DEFAULT, allow_pickle=False) as npz:
        return [name for name in npz.files if name != METADATA_KEY]


def _cases():
    cases = [(f"missing {name}", name, _missing(name)) for name in _array_names()]
    cases += [
        ("missing metadata", "no metadata", lambda p, a, m, t: write(p, a, None)),
        # dtypes: real floats only
        ("bool weights", "motion.0.weight", _changed("motion.0.weight", lambda a: a > 0)),
        ("complex weights", "gating.1.weight", _changed("gating.1.weight", lambda a: a.astype(np.complex64))),
        ("string norms", "norm.x_std", _changed("norm.x_std", lambda a: a.astype(str))),
        ("int bias", "motion.1.bias", _changed("motion.1.bias", lambda a: (a * 100).astype(np.int32))),
        ("uint8 weights", "control.encoder.1.weight",
         _changed("control.encoder.1.weight", lambda a: a.astype(np.uint8))),
        ("float128 weights", "gating.2.bias", _changed("gating.2.bias", lambda a: a.astype(np.longdouble))),
        ("structured array", "norm.g_mean",
         _changed("norm.g_mean", lambda a: np.zeros(a.shape, dtype=[("x", "<f4"), ("y", "<f4")]))),
        # shapes: against the layout and each other
        ("control encoder bias shape", "control.encoder.0.bias",
         _changed("control.encoder.0.bias", lambda a: a[:-1])),
        ("control decoder weight shape", "control.decoder.1.bias",
         _changed("control.decoder.1.weight", lambda a: a[:, :-3])),
        ("transposed motion weight", "motion.0.weight", _changed("motion.0.weight", lambda a: np.swapaxes(a, 1, 2))),
        ("seven experts in the gating", "gating.2.bias", _changed("gating.2.weight", lambda a: a[:, :7])),
        ("norm one short", "norm.y_mean", _changed("norm.y_mean", lambda a: a[:-1])),
        ("scalar norm", "norm.g_std", _changed("norm.g_std", lambda a: np.float32(1.0))),
        ("latent std length", "control.latent_std", _changed("control.latent_std", lambda a: a[:5])),
        ("a layer past the end", "gating.3.bias",
         lambda p, a, m, t: write(p, dict(a, **{"gating.3.weight": a["gating.2.weight"]}), m)),
        ("an unknown array", "extra", lambda p, a, m, t: write(p, dict(a, extra=np.zeros(3, np.float32)), m)),
        # values: finite and of a trained network's size
        ("NaN weight", "motion.0.weight", _changed("motion.0.weight", lambda a: np.where(a == a.max(), np.nan, a))),
        ("inf norm", "norm.x_mean", _changed("norm.x_mean", lambda a: np.where(a == a.max(), np.inf, a))),
        ("-inf bias", "control.decoder.0.bias", _changed("control.decoder.0.bias", lambda a: a - np.inf)),
        ("float16-max weights", "motion.1.weight",
         _changed("motion.1.weight", lambda a: np.full_like(a, np.finfo(np.float16).max))),
        ("huge float32 weight", "gating.0.weight",
         _changed("gating.0.weight", lambda a: a.astype(np.float32) * 1e6)),
        ("1e300 float64 norm", "norm.y_std", _changed("norm.y_std", lambda a: a.astype(np.float64) * 1e300)),
        ("zero std", "norm.x_std", _changed("norm.x_std", lambda a: np.where(a == a.min(), 0.0, a))),
        ("negative latent std", "control.latent_std", _changed("control.latent_std", lambda a: -a)),
        # the file
        ("truncated to half", "not a readable model bundle",
         lambda p, a, m, t: p.write_bytes(DEFAULT.read_bytes()[:DEFAULT.stat().st_size // 2]) and p),
        ("truncated to 100 bytes", "not a readable model bundle",
         lambda p, a, m, t: p.write_bytes(DEFAULT.read_bytes()[:100]) and p),
        ("empty file", "not a readable model bundle", lambda p, a, m, t: p.write_bytes(b"") is not None and p),
        ("random bytes", "not a readable model bundle",
         lambda p, a, m, t: p.write_bytes(np.random.default_rng(0).bytes(4096)) and p),
        ("a bare npy renamed", "single .npy array",
         lambda p, a, m, t: p.write_bytes(npy_bytes(a["motion.0.weight"])) and p),
        ("a junk member", "readme.txt", lambda p, a, m, t: rezip(p, DEFAULT, [("readme.txt", b"hello")])),
        ("a member in a folder", "sub/x.npy",
         lambda p, a, m, t: rezip(p, DEFAULT, [("sub/x.npy", npy_bytes(np.zeros(2, np.float32)))])),
        ("a member twice", "'norm.x_mean.npy' twice",
         lambda p, a, m, t: rezip(p, DEFAULT, [("norm.x_mean.npy", npy_bytes(a["norm.x_mean"]))])),
        ("a header declaring 3.6 TiB", "3.6 TiB", lambda p, a, m, t: rezip(
            p, DEFAULT, replace=("motion.0.weight.npy", npy_bytes(header={
                "descr": "<f4", "fortran_order": False, "shape": (10 ** 12,)})))),
        ("a corrupt header", "corrupt header", lambda p, a, m, t: rezip(
            p, DEFAULT, replace=("norm.x_std.npy", b"\x93NUMPY\x01\x00\x10\x00{'descr': <<<<}\n" + b"\0" * 32))),
        ("a flipped data byte", "motion.2.bias.npy", lambda p, a, m, t: _flip_stored_byte(p, "motion.2.bias.npy")),
        ("an object array", "Python object",
         lambda p, a, m, t: rezip(p, DEFAULT, replace=("norm.x_mean.npy", npy_bytes(
             np.array([_Payload(t / "executed")] * 3, dtype=object))))),
        # the metadata
        ("metadata not JSON", "metadata is corrupt", _raw_meta(b"{not json")),
        ("metadata not UTF-8", "not UTF-8", _raw_meta(b"\xff\xfe{}")),
        ("metadata a list", "not an object", _raw_meta(b"[1, 2]")),
        ("metadata float array", METADATA_KEY,
         lambda p, a, m, t: write(p, dict(a, **{METADATA_KEY: np.zeros(4, np.float32)}), None)),
        ("metadata nested 200,000 deep", "nested 200000 deep", _raw_meta(_deep(200_000))),
        ("metadata nested in a field", "nested", _meta(_set(["config"], json.loads(_deep(40))))),
        ("metadata of 2 MiB", "__metadata__", _meta(_set(["created"], "x" * (2 << 20)))),
        ("format wrong", "'format'", _meta(_set(["format"], "other"))),
        ("format version a string", "format version", _meta(_set(["format_version"], "1"))),
        ("format version true", "format version", _meta(_set(["format_version"], True))),
        ("dtype unknown", "'dtype'", _meta(_set(["dtype"], "float8"))),
        ("layout missing", "'layout'", _meta(lambda m: m.pop("layout"))),
        ("layout a string", "'layout'", _meta(_set(["layout"], "x"))),
        ("layout bones numbers", "layout.posture_bones[0]", _meta(_set(["layout", "posture_bones"], [1, 2]))),
        ("layout another version", "feature layout", _meta(_set(["layout", "keys"], 99))),
        ("skeleton names a string", "skeleton.names", _meta(_set(["skeleton", "names"], "Hips"))),
        ("skeleton names numbers", "skeleton.names[3]", _meta(lambda m: m["skeleton"]["names"].__setitem__(3, 7))),
        ("skeleton parents out of order", "skeleton.parents[1]",
         _meta(lambda m: m["skeleton"]["parents"].__setitem__(1, 5))),
        ("skeleton offsets short", "skeleton.offsets", _meta(lambda m: m["skeleton"]["offsets"].pop())),
        ("skeleton offset NaN", "skeleton.offsets[2]",
         _meta(lambda m: m["skeleton"]["offsets"].__setitem__(2, [0, float("nan"), 0]))),
        ("skeleton tails wrong", "skeleton.tails[0]", _meta(lambda m: m["skeleton"]["tails"].__setitem__(0, 5))),
        ("skeleton roles number", "skeleton.roles.neck", _meta(_set(["skeleton", "roles", "neck"], 3))),
        ("skeleton a list", "'skeleton'", _meta(_set(["skeleton"], []))),
        ("dataset a string", "'dataset'", _meta(_set(["dataset"], "x"))),
        ("dataset rows a string", "dataset.rows", _meta(_set(["dataset", "rows"], "x"))),
        ("dataset rows 2^40", "dataset.rows", _meta(_set(["dataset", "rows"], 2 ** 40))),
        ("dataset clips numbers", "dataset.clips[0]", _meta(_set(["dataset", "clips"], [1, 2]))),
        ("dataset hash a list", "dataset.hash", _meta(_set(["dataset", "hash"], ["x"]))),
        ("network hidden a string", "network.hidden", _meta(_set(["network", "hidden"], "256"))),
        ("network hidden negative", "network.hidden[0]", _meta(_set(["network", "hidden"], [-1]))),
        ("config a list", "'config'", _meta(_set(["config"], [1]))),
    ]
    return cases


def _flip_stored_byte(path: Path, member: str) -> Path:
    """A copy of the default with the last data byte of a stored member flipped (its CRC now wrong)."""
    data = bytearray(DEFAULT.read_bytes())
    with zipfile.ZipFile(DEFAULT) as zf:
        info = zf.getinfo(member)
    name_len, extra_len = int.from_bytes(data[info.header_offset + 26:info.header_offset + 28], "little"), \
        int.from_bytes(data[info.header_offset + 28:info.header_offset + 30], "little")
    start = info.header_offset + 30 + name_len + extra_len
    data[start + info.compress_size - 1] ^= 0x01
    path.write_bytes(bytes(data))
    return path


CASES = _cases()


def test_the_table_is_big_enough():
    assert len(CASES) >= 40 and len({c[0] for c in CASES}) == len(CASES)


def test_the_shipped_default_loads():
    bundle = load_bundle(DEFAULT)
    assert bundle.experts == 8 and bundle.has_control_model and len(bundle.skeleton_names) == 31


def test_json_depth_against_a_reference():
    for text in ('{"a": [1, {"b": "[[[[[["}]}', "[]", "7", '"{"', '{"a\\"[": [[]]}', "[" * 50 + "]" * 50,
                 '[{"x": "\\\\"}, ["]"]]'):
        parsed, expected = json.loads(text), 0
        stack = [(parsed, 1)] if isinstance(parsed, (list, dict)) else []
        while stack:  # the depth walked on the parsed value
            value, level = stack.pop()
            expected = max(expected, level)
            children = value.values() if isinstance(value, dict) else value
            stack += [(c, level + 1) for c in children if isinstance(c, (list, dict))]
        assert json_depth(text) == expected, text
    assert MAX_METADATA_DEPTH >= 8


@pytest.mark.parametrize("case, names, build", CASES, ids=[c[0] for c in CASES])
def test_a_malformed_bundle_is_a_named_error(parts, tmp_path, case, names, build):
    arrays, meta = parts
    path = build(tmp_path / "bad.npz", arrays, meta, tmp_path)
    assert path == tmp_path / "bad.npz" and path.is_file()
    with pytest.raises(CourtsideError) as error:
        load_bundle(path)
    message = str(error.value)
    assert error.value.path == str(path) and str(path) in message
    assert names in message, message
    assert not (tmp_path / "executed").exists()  # a pickle never runs

    # ... and through `courtside synthesize --model` (in this process: any other exception fails here)
    from courtside.commands import synthesize

    parser = argparse.ArgumentParser()
    synthesize.add_arguments(parser)
    out = tmp_path / "out.bvh"
    code = synthesize.run(parser.parse_args(["--controls", "stop", "--seconds", "0.2", "--model", str(path),
                                             "--out", str(out), "--quiet"]))
    assert code != 0 and not out.exists()
    path.unlink()


@pytest.mark.parametrize("case", ["a bare npy renamed", "metadata nested 200,000 deep", "control encoder bias shape",
                                  "a header declaring 3.6 TiB"])
def test_synthesize_command_prints_one_error_line(parts, tmp_path, case):
    arrays, meta = parts
    build = next(c[2] for c in CASES if c[0] == case)
    path = build(tmp_path / "bad.npz", arrays, meta, tmp_path)
    out = tmp_path / "out.bvh"
    run = subprocess.run([sys.executable, "-m", "courtside", "synthesize", "--controls", "stop", "--seconds",
                          "0.2", "--model", str(path), "--out", str(out)], cwd=REPO, capture_output=True, text=True,
                         env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert run.returncode == 1, run.stderr
    assert "Traceback" not in run.stderr and run.stderr.startswith("error: ") and str(path) in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1 and not out.exists()


def test_the_default_still_synthesizes(tmp_path):
    from courtside.commands import synthesize

    parser = argparse.ArgumentParser()
    synthesize.add_arguments(parser)
    out = tmp_path / "ok.bvh"
    assert synthesize.run(parser.parse_args(["--controls", "stop", "--seconds", "0.5", "--out", str(out),
                                             "--quiet"])) == 0
    assert out.stat().st_size > 1000
