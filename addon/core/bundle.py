"""The model bundle: a trained network as one npz file of arrays plus JSON metadata (numpy only).

The runtime inside Blender loads a bundle without torch. Everything in the file is a plain array,
read with `allow_pickle=False`; the metadata is UTF-8 JSON stored as a uint8 array under
`__metadata__`. Every weight is stored so that a layer is `y = x @ W + b`:

    gating.{i}.weight   (in, out)        gating.{i}.bias   (out,)        phases -> expert weights
    motion.{i}.weight   (K, in, out)     motion.{i}.bias   (K, out)      one matrix per expert
    control.encoder.{i}.weight / .bias, control.decoder.{i}.weight / .bias   (the control autoencoder)
    norm.x_mean, norm.x_std, norm.g_mean, norm.g_std, norm.y_mean, norm.y_std
    control.latent_mean, control.latent_std  (per latent dimension, over the training set)

The metadata holds the feature layout (`FeatureLayout.to_json()`), the skeleton (names, roles), the
network sizes, the training configuration, the dataset hash and the versions that made it. With
`float16=True` the network weights are stored as float16 (half the size); the normalisation and the
latent statistics always stay float32, and `load_bundle` hands every array back as float32.
"""
from __future__ import annotations

import json
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .atomic import write_atomic
from .errors import CourtsideError
from .features import FeatureLayout

BUNDLE_FORMAT = "courtside-bundle"
BUNDLE_VERSION = 1
METADATA_KEY = "__metadata__"
FLOAT32_PREFIXES = ("norm.", "control.latent_")  # never stored in float16
NORM_NAMES = ("x_mean", "x_std", "g_mean", "g_std", "y_mean", "y_std")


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
    _check(path, arrays, meta)
    arrays[METADATA_KEY] = json_array(meta)
    write_atomic(path, lambda f: np.savez(f, **arrays))
    return path.stat().st_size


def load_bundle(path, expect_skeleton=None) -> Bundle:
    """Read and check a bundle. `expect_skeleton`: bone names (or a Skeleton) the character has.

    Every problem (missing, truncated or corrupt file, another format version, weights that do not
    fit the layout, a network trained for another skeleton) is a CourtsideError naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise CourtsideError("no such model bundle", path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        raise CourtsideError(f"not a readable model bundle (corrupt or truncated file: {exc})", path) from None
    if METADATA_KEY not in arrays:
        raise CourtsideError("not a Courtside model bundle (no metadata)", path)
    try:
        meta = array_json(arrays.pop(METADATA_KEY))
    except (ValueError, UnicodeDecodeError) as exc:
        raise CourtsideError(f"the bundle metadata is corrupt ({exc})", path) from None
    if not isinstance(meta, dict) or meta.get("format") != BUNDLE_FORMAT:
        raise CourtsideError("not a Courtside model bundle", path)
    if meta.get("format_version") != BUNDLE_VERSION:
        raise CourtsideError(f"bundle format version {meta.get('format_version')} is not supported "
                             f"by this Courtside (reads version {BUNDLE_VERSION})", path)
    layout = _check(path, arrays, meta)
    for name, value in arrays.items():
        if not np.isfinite(value).all():
            raise CourtsideError(f"the bundle is corrupt: '{name}' holds NaN or infinite values", path)
    if expect_skeleton is not None:
        _check_skeleton(path, meta, expect_skeleton)
    weights = {name: value.astype(np.float32, copy=False) for name, value in arrays.items()}
    return Bundle(path, weights, meta, layout, str(meta.get("dtype", "float32")))


def _check(path, arrays: dict, meta: dict) -> FeatureLayout:
    """The arrays fit the layout and each other; returns the layout."""
    try:
        layout = FeatureLayout.from_json(meta["layout"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CourtsideError(f"the bundle's feature layout does not match this Courtside version ({exc})",
                             path) from None

    def fail(problem):
        raise CourtsideError(f"the bundle does not fit its feature layout: {problem}", path)

    for name in NORM_NAMES:
        key, size = f"norm.{name}", {"x": layout.input_size, "g": layout.gating_size,
                                      "y": layout.output_size}[name[0]]
        if key not in arrays:
            fail(f"'{key}' is missing")
        if arrays[key].shape != (size,):
            fail(f"'{key}' has shape {arrays[key].shape}, expected ({size},)")
    gating, motion = _layers(arrays, "gating"), _layers(arrays, "motion")
    if not gating or not motion:
        fail("no gating or no motion network layers")
    size = layout.gating_size
    for i, (w, b) in enumerate(gating):
        if w.ndim != 2 or w.shape[0] != size or b.shape != (w.shape[1],):
            fail(f"gating layer {i} has shapes {w.shape}, {b.shape} (input {size})")
        size = w.shape[1]
    experts, size = size, layout.input_size
    for i, (w, b) in enumerate(motion):
        if w.ndim != 3 or w.shape[0] != experts or w.shape[1] != size or b.shape != (experts, w.shape[2]):
            fail(f"motion layer {i} has shapes {w.shape}, {b.shape} ({experts} experts, input {size})")
        size = w.shape[2]
    if size != layout.output_size:
        fail(f"the motion network gives {size} outputs, the layout has {layout.output_size}")
    control = layout.input("control")
    encoder, decoder = _layers(arrays, "control.encoder"), _layers(arrays, "control.decoder")
    if encoder or decoder:
        width = control.stop - control.start
        if not (encoder and decoder) or encoder[0][0].shape[0] != width or decoder[-1][0].shape[1] != width:
            fail(f"the control model does not map the {width} control values")
        latent = encoder[-1][0].shape[1]
        for key in ("control.latent_mean", "control.latent_std"):
            if key not in arrays or arrays[key].shape != (latent,):
                fail(f"'{key}' is missing or not ({latent},)")
    return layout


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
