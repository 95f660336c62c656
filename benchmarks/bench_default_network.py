"""Validation loss of the shipped default network on its held-out clips, per output group.

Rebuilds the dataset from ../shared/data/cmu with the settings stored in the bundle (or reads
--dataset), runs the numpy forward pass of the bundle (the runtime's code path) on every row, and
prints the MSE of the normalised outputs per output block for training and validation rows, next
to the baseline of predicting the training mean (about 1 by construction of the normalisation),
measured on the same rows. Columns without variation in the data (std 0 -> 1) are left out.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from addon.core.bundle import load_bundle  # noqa: E402
from addon.core.runtime.network import forward  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bundle", default=str(REPO / "presets/models/default.npz"))
    parser.add_argument("--dataset", help="dataset npz of the run (default: rebuild from the bundle's settings)")
    args = parser.parse_args()
    bundle = load_bundle(args.bundle)
    meta = bundle.metadata
    from training.data import load_dataset
    from training.dataset import DatasetSettings, build_dataset

    if args.dataset:
        data = load_dataset(args.dataset)
        X, G, Y, val, layout = data.X, data.G, data.Y, data.validation, data.layout
    else:
        clips = meta["dataset"].get("validation_clips") or []
        settings = DatasetSettings(paths=[str(REPO.parent / "shared/data/cmu")], validation_clips=clips)
        layout, arrays, _ = build_dataset(settings)
        X, G, Y, val = arrays["X"], arrays["G"], arrays["Y"], arrays["validation"]
    norm = {k: bundle[f"norm.{k}"] for k in ("x_mean", "x_std", "g_mean", "g_std", "y_mean", "y_std")}
    xn = (X - norm["x_mean"]) / norm["x_std"]
    gn = (G - norm["g_mean"]) / norm["g_std"]
    yn = (Y - norm["y_mean"]) / norm["y_std"]
    start = time.perf_counter()
    pred = np.concatenate([forward(bundle, xn[i:i + 4096], gn[i:i + 4096]) for i in range(0, len(xn), 4096)])
    seconds = time.perf_counter() - start
    print(f"bundle {Path(args.bundle).name}: {bundle.experts} experts, {len(X)} rows "
          f"({int(val.sum())} validation: {', '.join(meta['dataset'].get('validation_clips') or [])}); "
          f"forward pass {1e6 * seconds / len(X):.1f} us per row")
    print(f"{'output group':<16} {'columns':>7} {'train MSE':>10} {'val MSE':>10} {'mean baseline':>14}")
    for block in layout.outputs:
        s = block.slice
        live = norm["y_std"][s] != 1.0  # columns with variation in the data
        if not live.any():
            continue
        err = (pred[:, s] - yn[:, s])[:, live] ** 2
        print(f"{block.name:<16} {int(live.sum()):>7} {err[~val].mean():>10.4f} {err[val].mean():>10.4f} "
              f"{(yn[val][:, s][:, live] ** 2).mean():>14.4f}")
    err = (pred - yn) ** 2
    print(f"{'all':<16} {err.shape[1]:>7} {err[~val].mean():>10.4f} {err[val].mean():>10.4f} {(yn[val] ** 2).mean():>14.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
