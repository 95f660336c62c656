"""The training dataset file: one npz of arrays, read with allow_pickle=False.

    X           (N, layout.input_size)  float32  motion network inputs
    G           (N, layout.gating_size) float32  gating inputs (phase vectors, 13 keys x 5 bones x 2)
    Y           (N, layout.output_size) float32  outputs
    sequences   (S, 8) int64                     row indices of 8 consecutive frames (teacher forcing)
    validation  (N,) bool                        validation rows (the split is by clip)
    x_mean, x_std, g_mean, g_std, y_mean, y_std  per column, over the training rows (std 0 -> 1; Y's
                                                 over its known targets)
    y_known     (N, layout.output_size) bool     optional: False for an unknown target (left out of
                                                 the loss; `dataset.ball_target_mask`). Absent: all known
    layout, meta                                 JSON (uint8 UTF-8): FeatureLayout.to_json(), free dict
    hash                                         sha1 of meta["sources"], meta["settings"], layout, shapes
    format_version                               int

Column conventions the builder follows (the trainer's teacher forcing relies on them): the gating
block is (13 keys, contact bones, 2) key-major, key 6 = now; the output block 'phase_updates' is
(7 keys now..+1 s, contact bones, update vector 2 + state vector 2), as `motion_features.phase_updates`.
`meta` should hold "sources" (file names and content digests) and "settings" (the builder's
settings) so the hash identifies the data, and "skeleton" ({"names": [...], "roles": {...}}) for
the bundle.
"""
from __future__ import annotations

import hashlib
import json
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from addon.core.atomic import write_atomic
from addon.core.bundle import array_json, json_array
from addon.core.errors import CourtsideError
from addon.core.features import FeatureLayout

FORMAT_VERSION = 1
STD_EPSILON = 1e-6  # a column with a smaller std is constant: its std is set to 1


@dataclass(frozen=True, eq=False)
class Dataset:
    X: np.ndarray
    G: np.ndarray
    Y: np.ndarray
    sequences: np.ndarray
    validation: np.ndarray
    x_mean: np.ndarray
    x_std: np.ndarray
    g_mean: np.ndarray
    g_std: np.ndarray
    y_mean: np.ndarray
    y_std: np.ndarray
    layout: FeatureLayout
    meta: dict
    hash: str
    path: Path | None = None
    y_known: np.ndarray | None = None  # (N, outputs) bool; None: every target known

    @property
    def rows(self) -> int:
        return len(self.X)

    @property
    def sequence_length(self) -> int:
        return int(self.sequences.shape[1])

    def training_sequences(self) -> np.ndarray:
        """The sequences whose frames are all training rows."""
        return self.sequences[~self.validation[self.sequences].any(axis=1)]

    def training_rows(self) -> np.ndarray:
        return np.flatnonzero(~self.validation)

    def validation_rows(self) -> np.ndarray:
        return np.flatnonzero(self.validation)

    def norms(self) -> dict:
        return {name: getattr(self, name) for name in ("x_mean", "x_std", "g_mean", "g_std", "y_mean", "y_std")}


def dataset_hash(meta: dict, layout: FeatureLayout, shapes: dict) -> str:
    key = {"sources": meta.get("sources"), "settings": meta.get("settings"), "layout": layout.to_json(),
           "shapes": {k: list(v) for k, v in sorted(shapes.items())}}
    return hashlib.sha1(json.dumps(key, sort_keys=True, default=str).encode("utf-8")).hexdigest()


def column_norms(a: np.ndarray, rows: np.ndarray, known: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std per column over `rows` (float64 accumulation), std below STD_EPSILON -> 1;
    with `known` (same shape as `a`) over each column's known entries (none known: 0 and 1)."""
    sub = a[rows].astype(np.float64)
    if known is None:
        mean, std = sub.mean(axis=0), sub.std(axis=0)
    else:
        k = known[rows]
        count = np.maximum(k.sum(axis=0), 1)
        mean = np.where(k, sub, 0.0).sum(axis=0) / count
        std = np.sqrt(np.where(k, (sub - mean) ** 2, 0.0).sum(axis=0) / count)
    std[std < STD_EPSILON] = 1.0
    return mean.astype(np.float32), std.astype(np.float32)


def save_dataset(path, X, G, Y, sequences, validation, layout: FeatureLayout, meta: dict,
                 y_known: np.ndarray | None = None) -> Dataset:
    """Check, compute the norms and the hash, and write the dataset atomically. Returns it."""
    path = Path(path)
    X, G, Y = (np.ascontiguousarray(a, dtype=np.float32) for a in (X, G, Y))
    sequences = np.asarray(sequences)
    validation = np.asarray(validation)
    _check_arrays(path, X, G, Y, sequences, validation, layout)
    if y_known is not None:
        y_known = np.asarray(y_known)
        _check_known(path, y_known, Y)
    train = np.flatnonzero(~validation)
    norms = {}
    for name, a in (("x", X), ("g", G), ("y", Y)):
        norms[f"{name}_mean"], norms[f"{name}_std"] = column_norms(a, train, y_known if name == "y" else None)
    sequences = sequences.astype(np.int64)
    validation = validation.astype(bool)
    shapes = {"X": X.shape, "G": G.shape, "Y": Y.shape, "sequences": sequences.shape}
    digest = dataset_hash(meta, layout, shapes)
    try:
        meta_array = json_array(meta)
    except TypeError as exc:
        raise CourtsideError(f"dataset meta is not JSON ({exc})", path) from None
    arrays = dict(X=X, G=G, Y=Y, sequences=sequences, validation=validation, **norms,
                  layout=json_array(layout.to_json()), meta=meta_array,
                  hash=np.array(digest), format_version=np.array(FORMAT_VERSION))
    if y_known is not None:
        arrays["y_known"] = y_known
    write_atomic(path, lambda f: np.savez(f, **arrays))
    return Dataset(X, G, Y, sequences, validation, **norms, layout=layout, meta=dict(meta), hash=digest, path=path,
                   y_known=y_known)


def load_dataset(path, expect_layout: FeatureLayout | None = None) -> Dataset:
    """Read and check a dataset file; every problem is a CourtsideError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise CourtsideError("no such dataset file", path)
    names = ("X", "G", "Y", "sequences", "validation", "x_mean", "x_std", "g_mean", "g_std", "y_mean", "y_std",
             "layout", "meta", "hash", "format_version")
    try:
        with np.load(path, allow_pickle=False) as npz:
            missing = [n for n in names if n not in npz.files]
            if missing:
                raise CourtsideError(f"not a Courtside dataset (missing {', '.join(missing)})", path)
            a = {n: npz[n] for n in names}
            y_known = npz["y_known"] if "y_known" in npz.files else None
        version = int(a["format_version"])
        layout_json, meta = array_json(a["layout"]), array_json(a["meta"])
    except CourtsideError:
        raise
    except (OSError, ValueError, EOFError, KeyError, TypeError, UnicodeDecodeError, zipfile.BadZipFile,
            zlib.error) as exc:
        raise CourtsideError(f"not a readable dataset (corrupt or truncated file: {exc})", path) from None
    if version != FORMAT_VERSION:
        raise CourtsideError(f"dataset format version {version}; this Courtside reads {FORMAT_VERSION} "
                             "(rebuild the dataset)", path)
    try:
        layout = FeatureLayout.from_json(layout_json)
    except (KeyError, TypeError, ValueError) as exc:
        raise CourtsideError(f"layout mismatch: the dataset was built with another feature layout ({exc}); "
                             "rebuild it", path) from None
    if expect_layout is not None and expect_layout.fingerprint() != layout.fingerprint():
        raise CourtsideError(f"layout mismatch: the dataset has {_describe(layout)}, expected "
                             f"{_describe(expect_layout)}", path)
    _check_arrays(path, a["X"], a["G"], a["Y"], a["sequences"], a["validation"], layout)
    if y_known is not None:
        _check_known(path, y_known, a["Y"])
    for n in ("x", "g", "y"):
        size = {"x": layout.input_size, "g": layout.gating_size, "y": layout.output_size}[n]
        for part in ("mean", "std"):
            if a[f"{n}_{part}"].shape != (size,) or not np.isfinite(a[f"{n}_{part}"]).all():
                raise CourtsideError(f"the dataset is corrupt: '{n}_{part}' does not fit the layout", path)
    return Dataset(a["X"], a["G"], a["Y"], a["sequences"].astype(np.int64), a["validation"].astype(bool),
                   a["x_mean"], a["x_std"], a["g_mean"], a["g_std"], a["y_mean"], a["y_std"],
                   layout=layout, meta=meta, hash=str(a["hash"]), path=path, y_known=y_known)


def _check_known(path, y_known: np.ndarray, Y: np.ndarray) -> None:
    if y_known.shape != Y.shape or y_known.dtype != bool:
        raise CourtsideError(f"'y_known' must be a {Y.shape} bool array like Y, not {y_known.shape} {y_known.dtype}",
                             path)


def _describe(layout: FeatureLayout) -> str:
    return (f"{len(layout.posture_bones)} posture bones and {len(layout.contact_bones)} contact bones "
            f"({layout.input_size} inputs, {layout.gating_size} gating, {layout.output_size} outputs)")


def _check_arrays(path, X, G, Y, sequences, validation, layout: FeatureLayout) -> None:
    rows = len(X)
    if rows == 0:
        raise CourtsideError("the dataset is empty (no frames): nothing to train on", path)
    for name, a, size, what in (("X", X, layout.input_size, "inputs"), ("G", G, layout.gating_size, "gating inputs"),
                                ("Y", Y, layout.output_size, "outputs")):
        if a.ndim != 2 or a.shape[1] != size:
            raise CourtsideError(f"layout mismatch: {name} has shape {a.shape} but the feature layout has {size} "
                                 f"{what} ({_describe(layout)})", path)
        if len(a) != rows:
            raise CourtsideError(f"{name} has {len(a)} rows, X has {rows}", path)
    if validation.shape != (rows,) or validation.dtype != bool:
        raise CourtsideError(f"validation must be a ({rows},) bool array, not {validation.shape} {validation.dtype}",
                             path)
    if validation.all():
        raise CourtsideError("every row is a validation row: no training data", path)
    if sequences.ndim != 2 or sequences.shape[1] < 2 or not np.issubdtype(sequences.dtype, np.integer):
        raise CourtsideError(f"sequences must be an (S, 8) integer array, not {sequences.shape} {sequences.dtype}",
                             path)
    if len(sequences) == 0:
        raise CourtsideError("the dataset has no frame sequences (clips shorter than a sequence?)", path)
    if sequences.min() < 0 or sequences.max() >= rows:
        raise CourtsideError(f"sequences index rows outside 0..{rows - 1}", path)
    if validation[sequences].any(axis=1).all():
        raise CourtsideError("every sequence touches a validation row: no training sequences", path)
    for name, a, blocks in (("X", X, layout.inputs), ("G", G, layout.gating), ("Y", Y, layout.outputs)):
        _check_finite(path, name, a, blocks)


def _check_finite(path, name, a: np.ndarray, blocks) -> None:
    chunk = 1 << 16
    for start in range(0, len(a), chunk):
        bad = ~np.isfinite(a[start:start + chunk])
        if bad.any():
            row, col = np.argwhere(bad)[0]
            row += start
            block = next(b for b in blocks if b.start <= col < b.start + b.size)
            value = a[row, col]
            raise CourtsideError(f"{name} has a non-finite value ({value}) at row {row}, column {col}: "
                                 f"block '{block.name}', column {col - block.start} of {block.size}", path)
