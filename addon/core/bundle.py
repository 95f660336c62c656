"""The model bundle: a trained network as one npz file of arrays plus JSON metadata (numpy only).

The runtime inside Blender loads a bundle without torch. Everything in the file is a plain array,
read with `allow_pickle=False`; the metadata is UTF-8 JSON stored as a uint8 array under
`__metadata__`. Every weight is stored so that a layer is `y = x @ W + b`:

    gating.{i}.weight   (in, out)        gating.{i}.bias   (out,)        phases -> expert weights
                        (none in a pfnn or mlp bundle: metadata["network"]["architecture"],
                        addon/core/runtime/gating.py)
    motion.{i}.weight   (K, in, out)     motion.{i}.bias   (K, out)      one matrix per expert
    control.encoder.{i}.weight / .bias, control.decoder.{i}.weight / .bias   (the control autoencoder)
    norm.x_mean, norm.x_std, norm.g_mean, norm.g_std, norm.y_mean, norm.y_std
    control.latent_mean, control.latent_std  (per latent dimension, over the training set)
    start.x, start.g    (in,), (gating,)   optional: raw input rows of a training frame to start from
                        (a standing one-hand dribble; `training.export.start_row`). Without them the
                        runtime starts from the mean input row.

The metadata holds the feature layout (`FeatureLayout.to_json()`), the skeleton (names, roles), the
network sizes, the training configuration, the dataset hash and the versions that made it. With
`float16=True` the network weights are stored as float16 (half the size); the normalisation and the
latent statistics always stay float32, and `load_bundle` hands every array back as float32.
"""
from __future__ import annotations

import json
import math
import re
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .atomic import write_atomic
from .errors import CourtsideError
from .features import FeatureLayout
from .runtime.gating import ARCHITECTURES, architecture_of, experts_of, gating_input_size, uses_gating_network

BUNDLE_FORMAT = "courtside-bundle"
BUNDLE_VERSION = 1
METADATA_KEY = "__metadata__"
FLOAT32_PREFIXES = ("norm.", "control.latent_", "start.")  # never stored in float16
START_NAMES = ("start.x", "start.g")
NORM_NAMES = ("x_mean", "x_std", "g_mean", "g_std", "y_mean", "y_std")
LAYER_PREFIXES = ("gating", "motion", "control.encoder", "control.decoder")
_LAYER_NAME = re.compile(r"^(gating|motion|control\.encoder|control\.decoder)\.(\d{1,3})\.(weight|bias)$")
# Bounds of what a bundle may hold (the shipped default network: 6.8 MB, weights below 0.3, 5 KB of
# metadata 4 levels deep). Anything beyond them is a broken or hostile file, refused before use.
MAX_BUNDLE_BYTES = 1 << 30  # all arrays together, as declared
MAX_METADATA_BYTES = 1 << 20
MAX_METADATA_DEPTH = 16
MAX_MEMBERS = 512
MAX_WEIGHT = 1e4  # |w| of a network weight or bias (float16's largest, 65504, is no trained weight)
MAX_NORM = 1e6  # |mean| and std of the normalisation (metres, radians, contact weights)
MIN_STD = 1e-7  # the trainer sets a std below 1e-6 to 1
MAX_UNITS = 1 << 16  # units of one layer
MAX_BONES = 1024
MAX_LIST = 100_000
MAX_STRING = 4096


def json_array(data) -> np.ndarray:
    """JSON as a uint8 array (loads with allow_pickle=False)."""
    return np.frombuffer(json.dumps(data, sort_keys=True).encode("utf-8"), dtype=np.uint8).copy()


def array_json(array: np.ndarray):
    return json.loads(np.asarray(array, dtype=np.uint8).tobytes().decode("utf-8"))


# -- the bundle ------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Bundle:
    path: Path
    weights: dict  # name -> float32 array (norms and latent statistics included)
    metadata: dict
    layout: FeatureLayout
    stored_dtype: str  # "float32" or "float16": how the network weights were stored

    def __getitem__(self, name: str) -> np.ndarray:
        return self.weights[name]

    @property
    def experts(self) -> int:
        return int(self.weights["motion.0.weight"].shape[0])

    @property
    def skeleton_names(self) -> tuple[str, ...]:
        return tuple((self.metadata.get("skeleton") or {}).get("names") or ())

    def layers(self, prefix: str) -> list[tuple[np.ndarray, np.ndarray]]:
        """[(weight, bias), ...] of `prefix`.0, `prefix`.1, ... in order."""
        return _layers(self.weights, prefix)

    @property
    def has_control_model(self) -> bool:
        return "control.encoder.0.weight" in self.weights

    @property
    def has_start(self) -> bool:
        return "start.x" in self.weights


def _layers(weights: dict, prefix: str) -> list:
    out, i = [], 0
    while f"{prefix}.{i}.weight" in weights:
        out.append((weights[f"{prefix}.{i}.weight"], weights[f"{prefix}.{i}.bias"]))
        i += 1
    return out


def save_bundle(path, weights: dict, metadata: dict, float16: bool = False) -> int:
    """Write a bundle atomically; returns its size in bytes. `metadata` must hold "layout"."""
    path = Path(path)
    if METADATA_KEY in weights:
        raise ValueError(f"'{METADATA_KEY}' is reserved")
    if "layout" not in metadata:
        raise ValueError("bundle metadata needs the feature layout ('layout')")
    arrays = {}
    for name, value in weights.items():
        value = np.asarray(value)
        if not np.issubdtype(value.dtype, np.floating):
            raise ValueError(f"bundle array '{name}' is not floating point ({value.dtype})")
        keep32 = name.startswith(FLOAT32_PREFIXES)
        arrays[name] = value.astype(np.float16 if float16 and not keep32 else np.float32)
    meta = dict(metadata, format=BUNDLE_FORMAT, format_version=BUNDLE_VERSION,
                dtype="float16" if float16 else "float32")
    check_metadata(path, meta)
    _check(path, arrays, meta)
    arrays[METADATA_KEY] = json_array(meta)
    write_atomic(path, lambda f: np.savez(f, **arrays))
    return path.stat().st_size


def load_bundle(path, expect_skeleton=None) -> Bundle:
    """Read and check a bundle. `expect_skeleton`: bone names (or a Skeleton) the character has.

    Everything is checked before anything is used, cheapest first: the file is a zip of .npy
    arrays; every array's header (real floats only, a declared size the file can hold and within
    MAX_BUNDLE_BYTES); the metadata (bounded JSON, every field type-checked); every expected array
    there with the shape the layout and the other arrays give it (all from the headers, before any
    weight is read); then every value finite and of a sane size. Every problem is a CourtsideError
    naming the file and the array or field.
    """
    path = Path(path)
    if not path.is_file():
        raise CourtsideError("no such model bundle", path)
    _check_file_kind(path)
    try:
        with zipfile.ZipFile(path) as zf:
            infos = {info.filename[:-len(".npy")]: info for info in _checked_members(path, zf)}
            shapes = {}
            for name, info in infos.items():
                with zf.open(info) as f:
                    shapes[name] = _Shape(_check_header(path, name, f, info.file_size))
            if METADATA_KEY not in infos:
                raise CourtsideError("not a Courtside model bundle (no metadata)", path)
            meta = _read_metadata(path, _read_array(zf, infos.pop(METADATA_KEY)))
            shapes.pop(METADATA_KEY)
            _check_format(path, meta)
            check_metadata(path, meta)
            layout = _check(path, shapes, meta)
            arrays = {name: _read_array(zf, info) for name, info in infos.items()}
    except CourtsideError:
        raise
    except (OSError, ValueError, EOFError, KeyError, RuntimeError, NotImplementedError, zipfile.BadZipFile,
            zlib.error) as exc:
        raise CourtsideError(f"not a readable model bundle (corrupt or truncated file: {exc})", path) from None
    weights = _check_values(path, arrays)
    if expect_skeleton is not None:
        _check_skeleton(path, meta, expect_skeleton)
    return Bundle(path, weights, meta, layout, str(meta.get("dtype", "float32")))


def _check_format(path, meta: dict) -> None:
    if meta.get("format") != BUNDLE_FORMAT:
        raise CourtsideError(f"not a Courtside model bundle (metadata field 'format' is not '{BUNDLE_FORMAT}')",
                             path)
    version = meta.get("format_version")
    if version != BUNDLE_VERSION or isinstance(version, bool):
        raise CourtsideError(f"bundle format version {repr(version)[:40]} is not supported "
                             f"by this Courtside (reads version {BUNDLE_VERSION})", path)


# -- reading the file: headers before data ---------------------------------------------------------

class _Shape:
    """An array as its header declares it (what the shape checks need, before the data is read)."""

    def __init__(self, shape: tuple):
        self.shape = tuple(shape)
        self.ndim = len(self.shape)


def _check_file_kind(path: Path) -> None:
    try:
        with open(path, "rb") as f:
            head = f.read(6)
    except OSError as exc:
        raise CourtsideError(f"cannot read the model bundle ({exc.strerror or exc})", path) from None
    if head == b"\x93NUMPY":
        raise CourtsideError("this is a single .npy array, not a model bundle (an .npz: a zip of arrays)", path)
    if not zipfile.is_zipfile(path):
        raise CourtsideError("not a readable model bundle (not a zip / .npz file: corrupt or truncated)", path)


def _read_array(zf, info) -> np.ndarray:
    with zf.open(info) as f:
        return np.lib.format.read_array(f, allow_pickle=False)


def _checked_members(path, zf) -> list:
    infos = zf.infolist()
    if len(infos) > MAX_MEMBERS:
        raise CourtsideError(f"the bundle holds {len(infos)} files; a model bundle has at most {MAX_MEMBERS}", path)
    seen = set()
    total = 0
    for info in infos:
        name = info.filename
        if not name.endswith(".npy") or "/" in name or "\\" in name:
            raise CourtsideError(f"the bundle holds '{name[:80]}', which is not an array (.npy)", path)
        if name in seen:
            raise CourtsideError(f"the bundle holds '{name[:80]}' twice", path)
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise CourtsideError(f"'{name[:80]}' is compressed in a way numpy does not write", path)
        seen.add(name)
        total += info.file_size
    if total > MAX_BUNDLE_BYTES:
        raise CourtsideError(f"the bundle's arrays declare {_size(total)} in all; a model bundle is at most "
                             f"{_size(MAX_BUNDLE_BYTES)}", path)
    return infos


def _check_header(path, name: str, f, stored: int) -> tuple:
    """An array's dtype and declared size from its .npy header, before any data is read."""
    try:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(f)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        else:
            raise ValueError(f"npy format version {version} is not one numpy writes for plain arrays")
    except (ValueError, SyntaxError, TypeError, EOFError) as exc:
        raise CourtsideError(f"array '{name}' has a corrupt header ({exc})", path) from None
    if name == METADATA_KEY:
        if dtype != np.uint8 or len(shape) != 1:
            raise CourtsideError(f"the bundle metadata '{name}' is not a byte array ({dtype}, shape {shape})", path)
    elif dtype.kind != "f" or dtype.fields is not None or dtype.itemsize not in (2, 4, 8):
        raise CourtsideError(f"array '{name}' holds {_dtype_name(dtype)} values; a bundle's arrays are real "
                             "floating point (float16, float32 or float64)", path)
    if any(not isinstance(d, int) or d < 0 for d in shape):
        raise CourtsideError(f"array '{name}' has an invalid shape {shape}", path)
    declared = math.prod(shape) * dtype.itemsize
    limit = MAX_METADATA_BYTES if name == METADATA_KEY else MAX_BUNDLE_BYTES
    if declared > stored or declared > limit:
        raise CourtsideError(f"array '{name}' declares shape {shape} ({_size(declared)}), more than "
                             + ("the file holds" if declared > stored else f"the limit of {_size(limit)}"), path)
    return shape


def _dtype_name(dtype) -> str:
    return {"b": "boolean", "c": "complex", "U": "string", "S": "byte string", "O": "Python object",
            "i": "integer", "u": "unsigned integer", "V": "structured"}.get(dtype.kind, str(dtype))


def _size(n: int) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024
    return str(n)


# -- the metadata ------------------------------------------------------------------------------------------

def _read_metadata(path, array: np.ndarray) -> dict:
    data = np.asarray(array, dtype=np.uint8).tobytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CourtsideError(f"the bundle metadata is corrupt (not UTF-8: {exc.reason})", path) from None
    depth = json_depth(text)
    if depth > MAX_METADATA_DEPTH:
        raise CourtsideError(f"the bundle metadata is nested {depth} deep; at most {MAX_METADATA_DEPTH} levels "
                             "are read", path)
    try:
        meta = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise CourtsideError(f"the bundle metadata is corrupt ({str(exc)[:120]})", path) from None
    if not isinstance(meta, dict):
        raise CourtsideError(f"the bundle metadata is a JSON {type(meta).__name__}, not an object", path)
    return meta


_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')


def json_depth(text: str) -> int:
    """How deeply the JSON text nests arrays and objects (strings skipped), without parsing it."""
    bare = _JSON_STRING.sub("", text).encode("utf-8", "replace")
    code = np.frombuffer(bare, dtype=np.uint8)
    step = np.isin(code, (ord("["), ord("{"))).astype(np.int64) - np.isin(code, (ord("]"), ord("}")))
    return int(np.cumsum(step).max(initial=0))


class _Fields:
    """Type checks of metadata fields, each failure naming the field's dotted path."""

    def __init__(self, path):
        self.path = path

    def fail(self, field: str, problem: str):
        raise CourtsideError(f"bundle metadata field '{field}' {problem}", self.path)

    def get(self, meta: dict, field: str, kind, *, required=False, key=None):
        key = field.rsplit(".", 1)[-1] if key is None else key
        if key not in meta or meta[key] is None:
            if required:
                self.fail(field, "is missing")
            return None
        value = meta[key]
        ok = isinstance(value, kind) and not (isinstance(value, bool) and bool not in _tuple(kind))
        if not ok:
            names = " or ".join(_KIND_NAMES.get(k, k.__name__) for k in _tuple(kind))
            self.fail(field, f"must be {names} (it is {_KIND_NAMES.get(type(value), type(value).__name__)})")
        return value

    def strings(self, meta, field, *, required=False, limit=MAX_LIST, key=None):
        value = self.get(meta, field, list, required=required, key=key)
        if value is not None:
            if len(value) > limit:
                self.fail(field, f"has {len(value)} entries (at most {limit})")
            for i, item in enumerate(value):
                if not isinstance(item, str) or len(item) > MAX_STRING:
                    self.fail(f"{field}[{i}]", f"must be a string of at most {MAX_STRING} characters")
        return value

    def integers(self, meta, field, low, high, *, required=False):
        value = self.get(meta, field, list, required=required)
        if value is not None:
            if len(value) > MAX_LIST:
                self.fail(field, f"has {len(value)} entries (at most {MAX_LIST})")
            for i, item in enumerate(value):
                if not isinstance(item, int) or isinstance(item, bool) or not low <= item <= high:
                    self.fail(f"{field}[{i}]", f"must be a whole number in [{low}, {high}]")
        return value

    def vectors(self, meta, field, count, *, none_ok=False):
        value = self.get(meta, field, list)
        if value is not None:
            if len(value) != count:
                self.fail(field, f"has {len(value)} entries, the skeleton {count} bones")
            for i, item in enumerate(value):
                if item is None and none_ok:
                    continue
                if not (isinstance(item, list) and len(item) == 3
                        and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                                and abs(v) < MAX_NORM for v in item)):
                    self.fail(f"{field}[{i}]", "must be three finite numbers" + (" or null" if none_ok else ""))
        return value


_KIND_NAMES = {dict: "an object", list: "a list", str: "a string", int: "a whole number", float: "a number",
               bool: "true or false", type(None): "null"}


def _tuple(kind) -> tuple:
    return kind if isinstance(kind, tuple) else (kind,)


def check_metadata(path, meta: dict) -> None:
    """Every metadata field Courtside reads has the type it reads it as (and a sane size)."""
    f = _Fields(path)
    dtype = f.get(meta, "dtype", str)
    if dtype is not None and dtype not in ("float16", "float32"):
        f.fail("dtype", f"must be 'float16' or 'float32' (it is {dtype[:40]!r})")
    layout = f.get(meta, "layout", dict, required=True)
    f.strings(layout, "layout.posture_bones", required=True)
    f.strings(layout, "layout.contact_bones", required=True)
    for field in ("created",):
        f.get(meta, field, str)
    for field in ("config", "training", "versions", "control_model"):
        f.get(meta, field, dict)
    network = f.get(meta, "network", dict)
    if network is not None:
        f.integers(network, "network.hidden", 1, MAX_UNITS)
        f.integers(network, "network.gating_hidden", 1, MAX_UNITS)
        f.get(network, "network.experts", int)
        architecture = f.get(network, "network.architecture", str)
        if architecture is not None and architecture not in ARCHITECTURES:
            f.fail("network.architecture", f"names an unknown architecture {architecture[:40]!r} (this Courtside "
                   f"runs {', '.join(ARCHITECTURES)})")
    dataset = f.get(meta, "dataset", dict)
    if dataset is not None:
        f.strings(dataset, "dataset.clips")
        f.strings(dataset, "dataset.validation_clips")
        for field in ("dataset.hash", "dataset.path"):
            value = f.get(dataset, field, str)
            if value is not None and len(value) > MAX_STRING:
                f.fail(field, f"is longer than {MAX_STRING} characters")
        rows = f.get(dataset, "dataset.rows", int)
        if rows is not None and not 0 <= rows < 2 ** 31:
            f.fail("dataset.rows", "must be a whole number in [0, 2^31)")
        sources = f.get(dataset, "dataset.sources", list)
        for i, item in enumerate(sources or []):
            if not (isinstance(item, str) or (isinstance(item, dict) and isinstance(item.get("file", ""), str))):
                f.fail(f"dataset.sources[{i}]", "must be a file name or an object with a 'file' string")
    skeleton = f.get(meta, "skeleton", dict)
    if skeleton is not None:
        needs_names = any(skeleton.get(k) is not None for k in ("parents", "offsets", "tails"))
        names = f.strings(skeleton, "skeleton.names", limit=MAX_BONES, required=needs_names) or []
        if needs_names and not names:
            f.fail("skeleton.names", "is empty")
        if len(set(names)) != len(names):
            f.fail("skeleton.names", "names a bone twice")
        parents = f.integers(skeleton, "skeleton.parents", -1, MAX_BONES)
        if parents is not None:
            if len(parents) != len(names):
                f.fail("skeleton.parents", f"has {len(parents)} entries, the skeleton {len(names)} bones")
            for j, parent in enumerate(parents):
                if parent >= j:
                    f.fail(f"skeleton.parents[{j}]", "must name an earlier bone (or -1 for a root)")
        f.vectors(skeleton, "skeleton.offsets", len(names))
        f.vectors(skeleton, "skeleton.tails", len(names), none_ok=True)
        roles = f.get(skeleton, "skeleton.roles", dict)
        for role, value in (roles or {}).items():
            if isinstance(value, list):
                f.strings(roles, f"skeleton.roles.{role}", key=role)
            elif not isinstance(value, str):
                f.fail(f"skeleton.roles.{role}", "must be a bone name or a list of them")
# -- the arrays ----------------------------------------------------------------------------------------------

def _check(path, arrays: dict, meta: dict) -> FeatureLayout:
    """Every array the bundle needs is there, nothing else is, and the shapes fit the layout and each
    other; returns the layout."""
    try:
        layout = FeatureLayout.from_json(meta["layout"])
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise CourtsideError(f"the bundle's feature layout does not match this Courtside version ({exc})",
                             path) from None

    def fail(problem):
        raise CourtsideError(f"the bundle does not fit its feature layout: {problem}", path)

    layers = {prefix: set() for prefix in LAYER_PREFIXES}
    known = {f"norm.{name}" for name in NORM_NAMES} | {"control.latent_mean", "control.latent_std", *START_NAMES}
    for name in arrays:
        match = _LAYER_NAME.match(name)
        if match:
            layers[match.group(1)].add(int(match.group(2)))
        elif name not in known:
            fail(f"'{name[:80]}' is no array of a Courtside network")
    for prefix, indices in layers.items():
        for i in range(max(indices, default=-1) + 1):
            for part in ("weight", "bias"):
                if f"{prefix}.{i}.{part}" not in arrays:
                    fail(f"'{prefix}.{i}.{part}' is missing")

    for name in NORM_NAMES:
        key, size = f"norm.{name}", {"x": layout.input_size, "g": layout.gating_size,
                                      "y": layout.output_size}[name[0]]
        if key not in arrays:
            fail(f"'{key}' is missing")
        if arrays[key].shape != (size,):
            fail(f"'{key}' has shape {arrays[key].shape}, expected ({size},)")
    starts = [name for name in START_NAMES if name in arrays]
    if starts and len(starts) != len(START_NAMES):
        fail(f"'{starts[0]}' without '{(set(START_NAMES) - set(starts)).pop()}'")
    for name, size in zip(START_NAMES, (layout.input_size, layout.gating_size)):
        if name in arrays and arrays[name].shape != (size,):
            fail(f"'{name}' has shape {arrays[name].shape}, expected ({size},)")
    gating, motion = _layers(arrays, "gating"), _layers(arrays, "motion")
    architecture = architecture_of(meta)
    if uses_gating_network(architecture):
        if not gating or not motion:
            fail("no gating or no motion network layers ('gating.0.weight', 'motion.0.weight')")
        experts = _chain(fail, "gating", gating, gating_input_size(architecture, layout))
        source = "as the gating network gives"
    else:  # pfnn: 4 experts blended by the phase function; mlp: one expert; no gating network
        if gating:
            fail(f"a '{architecture}' network has no gating network, but 'gating.0.weight' is there")
        if not motion:
            fail("no motion network layers ('motion.0.weight')")
        experts, source = experts_of(architecture, 0), f"as a '{architecture}' network has"
    size = layout.input_size
    for i, (w, b) in enumerate(motion):
        if w.ndim != 3 or w.shape[0] != experts or w.shape[1] != size or w.shape[2] < 1:
            fail(f"'motion.{i}.weight' has shape {w.shape}, expected ({experts}, {size}, n) "
                 f"({experts} experts, {source})")
        if b.shape != (experts, w.shape[2]):
            fail(f"'motion.{i}.bias' has shape {b.shape}, expected ({experts}, {w.shape[2]})")
        size = w.shape[2]
    if size != layout.output_size:
        fail(f"the motion network gives {size} outputs, the layout has {layout.output_size}")
    control = layout.input("control")
    width = control.stop - control.start
    encoder, decoder = _layers(arrays, "control.encoder"), _layers(arrays, "control.decoder")
    if encoder or decoder:
        if not (encoder and decoder):
            fail("the control model needs both 'control.encoder' and 'control.decoder' layers")
        latent = _chain(fail, "control.encoder", encoder, width)
        if _chain(fail, "control.decoder", decoder, latent) != width:
            fail(f"'control.decoder.{len(decoder) - 1}.weight' gives {decoder[-1][0].shape[1]} values, the "
                 f"control block has {width}")
        for key in ("control.latent_mean", "control.latent_std"):
            if key not in arrays or arrays[key].shape != (latent,):
                fail(f"'{key}' is missing or not ({latent},)")
    else:
        for key in ("control.latent_mean", "control.latent_std"):
            if key in arrays:
                fail(f"'{key}' without a control model")
    return layout


def _chain(fail, prefix: str, layers: list, size: int) -> int:
    """Dense layers (in, out), (out,) that follow on from `size`; returns the last output size."""
    for i, (w, b) in enumerate(layers):
        if w.ndim != 2 or w.shape[0] != size or w.shape[1] < 1:
            fail(f"'{prefix}.{i}.weight' has shape {w.shape}, expected ({size}, n)")
        if b.shape != (w.shape[1],):
            fail(f"'{prefix}.{i}.bias' has shape {b.shape}, expected ({w.shape[1]},)")
        size = w.shape[1]
    return size


def _check_values(path, arrays: dict) -> dict:
    """The arrays as float32, each finite and of a size a trained network has: weights below
    MAX_WEIGHT, norms below MAX_NORM with a std of at least MIN_STD (the latent std >= 0: a latent
    unit may be unused)."""
    out = {}
    for name, value in arrays.items():
        # float16 maths is slow in numpy: check in float32 (exact), float64 before it is narrowed
        wide = value if value.dtype == np.float64 else value.astype(np.float32)
        largest = float(np.abs(wide).max(initial=0.0))  # NaN when any value is NaN
        if not math.isfinite(largest):
            raise CourtsideError(f"the bundle is corrupt: '{name}' holds NaN or infinite values", path)
        limit = MAX_NORM if name.startswith(FLOAT32_PREFIXES) else MAX_WEIGHT
        if largest >= limit:
            raise CourtsideError(f"the bundle is corrupt: '{name}' holds values up to {largest:.3g} "
                                 f"(a trained network's stay below {limit:.0e})", path)
        if name.startswith("norm.") and name.endswith("_std") and float(wide.min(initial=1.0)) < MIN_STD:
            raise CourtsideError(f"the bundle is corrupt: '{name}' has a standard deviation of "
                                 f"{float(wide.min()):.3g} (below {MIN_STD:g})", path)
        if name == "control.latent_std" and float(wide.min(initial=0.0)) < 0:
            raise CourtsideError(f"the bundle is corrupt: '{name}' has a negative standard deviation", path)
        out[name] = wide.astype(np.float32, copy=False)
    return out


def _check_skeleton(path, meta: dict, expect) -> None:
    names = tuple(getattr(expect, "names", expect))
    have = tuple((meta.get("skeleton") or {}).get("names") or ())
    if names == have:
        return
    missing = [n for n in have if n not in names]
    extra = [n for n in names if n not in have]
    detail = []
    if missing:
        detail.append(f"the character lacks {', '.join(missing[:6])}" + (" ..." if len(missing) > 6 else ""))
    if extra:
        detail.append(f"the network does not know {', '.join(extra[:6])}" + (" ..." if len(extra) > 6 else ""))
    if not detail:
        detail.append("the bones are in another order")
    raise CourtsideError(f"this network was trained for another skeleton ({len(have)} bones; the character has "
                         f"{len(names)}): " + "; ".join(detail), path)
