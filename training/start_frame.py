"""Give a model bundle a start frame (`start.x` / `start.g`, docs/runtime.md "The start frame"):

    python -m training.start_frame BUNDLE DATASET [--out OUT]

The exporter stores one in every bundle it writes; this adds it to a bundle exported before it did,
picking the frame from DATASET (the bundle's own training dataset, or one built with the same
feature layout and skeleton) as the exporter would (`export.start_row`). The network's weights are
copied unchanged. Without --out the bundle is rewritten in place (atomically: an error leaves it as
it was).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from addon.core.bundle import load_bundle, save_bundle
from addon.core.errors import CourtsideError

from .data import load_dataset
from .export import start_frame

WRITTEN_BY_SAVE = ("format", "format_version", "dtype")  # metadata keys save_bundle sets itself


def add_start_frame(bundle_path, dataset_path, out=None) -> dict:
    """Write `out` (default: the bundle itself) with the start frame from the dataset; returns the
    start metadata (row, clip, mirrored, shift, frame) plus "own_dataset" (the hashes match)."""
    bundle = load_bundle(bundle_path)
    data = load_dataset(dataset_path, expect_layout=bundle.layout)
    names = tuple((data.meta.get("skeleton") or {}).get("names") or ())
    if names and bundle.skeleton_names and names != bundle.skeleton_names:
        raise CourtsideError(f"the dataset's skeleton ({len(names)} joints) is not the bundle's "
                             f"({len(bundle.skeleton_names)} joints) {bundle_path}", dataset_path)
    start, start_meta = start_frame(data)
    weights = {**bundle.weights, **start}
    metadata = {k: v for k, v in bundle.metadata.items() if k not in WRITTEN_BY_SAVE}
    metadata["start"] = start_meta
    save_bundle(Path(out or bundle_path), weights, metadata, float16=bundle.stored_dtype == "float16")
    own = (bundle.metadata.get("dataset") or {}).get("hash") == data.hash
    return dict(metadata["start"], own_dataset=own)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m training.start_frame", description=__doc__.split("\n\n")[0])
    parser.add_argument("bundle", type=Path, help="model bundle (.npz)")
    parser.add_argument("dataset", type=Path, help="training dataset (.npz) with the bundle's feature layout")
    parser.add_argument("--out", type=Path, help="write here instead of rewriting the bundle")
    args = parser.parse_args(argv)
    try:
        start = add_start_frame(args.bundle, args.dataset, args.out)
    except CourtsideError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    source = "its own training dataset" if start["own_dataset"] else "a dataset other than its own (hash differs)"
    print(f"{args.out or args.bundle}: start frame {start.get('clip')} frame {start.get('frame')} "
          f"({'mirrored' if start.get('mirrored') else 'as captured'}, shift {start.get('shift')}) from {source}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
