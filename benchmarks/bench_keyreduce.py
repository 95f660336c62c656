"""Keyframe reduction speed: `reduce_groups` (all channel groups at once) against `reduce_keys` called
once per group, on the same curves in the same run.

The curves: 1,800 frames x 62 groups (31 bones' quaternions and locations, as a baked CMU character):
smooth sines plus a slow random walk, the shape of mocap channels. Both paths keep exactly the same
keys (checked); maximum errors 1e-4 (the random walk keeps nearly every key: the worst case) and 1e-3.

This replaces the wall-clock assertion that was in tests/test_keyreduce.py: timing belongs here,
where a loaded machine gives a slower number, not a failed test.

Run: python benchmarks/bench_keyreduce.py [--frames 1800] [--groups 62] [--repeat 5]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from addon.core.keyreduce import reduce_groups, reduce_keys  # noqa: E402


def curves(frames: int, groups: int) -> list[np.ndarray]:
    t = np.arange(frames) / 30.0
    out = []
    for g in range(groups):
        rng = np.random.default_rng(g)
        k = 4 if g % 2 == 0 else 3
        base = np.stack([np.sin(t * (1.0 + c) + c) * (0.3 + 0.1 * c) for c in range(k)], axis=1)
        out.append(base + 0.002 * np.cumsum(rng.normal(size=(frames, k)), axis=0) / np.sqrt(frames))
    return out


def best_of(repeat: int, fn):
    times, result = [], None
    for _ in range(repeat):
        started = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - started)
    return min(times), result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1800)
    parser.add_argument("--groups", type=int, default=62)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--max-error", type=float, nargs="+", default=[1e-4, 1e-3])
    args = parser.parse_args(argv)

    frames = np.arange(1, args.frames + 1, dtype=np.float64)
    groups = curves(args.frames, args.groups)
    keys_in = args.frames * args.groups
    same = True
    for max_error in args.max_error:
        batched_s, batched = best_of(args.repeat, lambda: reduce_groups(frames, groups, max_error))
        single_s, single = best_of(args.repeat, lambda: [reduce_keys(frames, g, max_error) for g in groups])
        agree = all(np.array_equal(a, b) for a, b in zip(batched, single))
        same = same and agree
        kept = sum(map(len, batched))
        print(f"{args.groups} groups x {args.frames} frames, max error {max_error:g}, best of {args.repeat}")
        print(f"  reduce_groups (batched): {batched_s * 1e3:8.1f} ms  {keys_in / batched_s / 1e6:6.2f} M keys/s in")
        print(f"  reduce_keys per group:   {single_s * 1e3:8.1f} ms  {keys_in / single_s / 1e6:6.2f} M keys/s in")
        print(f"  ratio {single_s / batched_s:.2f}x; {kept} of {keys_in} keys kept; same keys: {agree}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
