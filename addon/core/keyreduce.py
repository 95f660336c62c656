"""Keyframe reduction for linearly interpolated keys, under a maximum error (numpy only).

A channel group (a bone's quaternion, its location, the ball's position) is reduced as one: its
components share one set of key frames, so a bone keeps whole poses at its keys. The kept keys are
a subset of the original ones, the first and the last always kept, such that linear interpolation
between the kept keys reproduces every original value within `max_error` (absolute, per
component): |interp(frame_i) - values_i| <= max_error for every original key i and component.

The method is Ramer-Douglas-Peucker, run for every group at once: each pass interpolates every
group between its kept keys in a few array operations, and splits every segment that is off by
more than the error at its worst key. A segment whose interior already fits is never touched
again, so a piecewise-linear curve comes back as exactly its corner keys and a constant as its
two ends.
"""
from __future__ import annotations

import numpy as np

# Rounding slack on top of max_error: interpolation in float64 of values that lie exactly on a line
# is off by a few ulps, and error 0 must still drop those keys.
_ULPS = 16.0


def reduce_keys(frames, values, max_error: float) -> np.ndarray:
    """Indices (ascending, int64) of the keys to keep of one group: frames (n,), values (n,) or (n, k)."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    return reduce_groups(frames, [values], max_error)[0]


def reduce_groups(frames, groups, max_error) -> list[np.ndarray]:
    """`reduce_keys` for many groups sharing the frames (n,): groups is a list of (n, k_g) arrays,
    max_error a number or one per group. Returns one index array per group."""
    frames = np.asarray(frames, dtype=np.float64)
    n = len(frames)
    if frames.ndim != 1:
        raise ValueError("frames must be one-dimensional")
    if n > 1 and not np.all(np.diff(frames) > 0):
        raise ValueError("frames must be strictly increasing")
    groups = [np.asarray(g, dtype=np.float64) for g in groups]
    groups = [g.reshape(n, -1) if g.ndim != 2 else g for g in groups]
    count = len(groups)
    errors = np.broadcast_to(np.asarray(max_error, dtype=np.float64), (count,))
    if np.any(~np.isfinite(errors)) or np.any(errors < 0):
        raise ValueError(f"max_error must be finite and >= 0, not {max_error!r}")
    if any(len(g) != n for g in groups):
        raise ValueError(f"every group needs one row per frame ({n})")
    if any(not np.isfinite(g).all() for g in groups):
        raise ValueError("values must be finite")
    if count == 0 or n <= 2:
        return [np.arange(n, dtype=np.int64) for _ in groups]
    width = max(g.shape[1] for g in groups)
    # (G, n, K), groups padded with zero columns (which interpolate exactly).
    stacked = np.zeros((count, n, width))
    for i, g in enumerate(groups):
        stacked[i, :, :g.shape[1]] = g
    scale = np.maximum(np.abs(stacked).max(axis=(1, 2)), 1.0)
    tolerance = errors + _ULPS * np.finfo(np.float64).eps * scale  # per group

    kept = np.zeros((count, n), dtype=bool)
    kept[:, 0] = kept[:, -1] = True
    columns = np.ascontiguousarray(stacked.reshape(count * n, width).T)  # (K, G * n)
    # Keys whose segment may still be off; a segment that fits is never split again, so only the keys
    # of the segments split in the last pass are looked at again.
    open_keys = ~kept
    while True:
        candidates = np.flatnonzero(open_keys)
        if not len(candidates):
            break
        # The kept keys around every candidate: a before it, b after it (each row starts and ends kept).
        kept_keys = np.flatnonzero(kept)
        segment = np.searchsorted(kept_keys, candidates)  # the run between kept keys it lies in
        a, b = kept_keys[segment - 1], kept_keys[segment]
        at = frames[candidates % n]
        fa, fb = frames[a % n], frames[b % n]
        t = (at - fa) / (fb - fa)
        # (K, m) per component rows: np.take along the keys is much faster than row gathers.
        va = np.take(columns, a, axis=1)
        played = np.take(columns, b, axis=1)
        played -= va
        played *= t
        played += va
        played -= np.take(columns, candidates, axis=1)
        np.abs(played, out=played)
        err = np.maximum.reduce(played, axis=0)
        # The candidates are in order, so each segment's keys are one run of them.
        bounds = np.flatnonzero(np.r_[True, segment[1:] != segment[:-1]])
        lengths = np.diff(np.append(bounds, len(candidates)))
        worst = np.maximum.reduceat(err, bounds)
        split = np.repeat(worst > tolerance[candidates[bounds] // n], lengths)
        if not split.any():
            break
        # The worst key of every segment that is off (the first of equal ones) becomes a kept key.
        at_worst = np.flatnonzero(split & (err == np.repeat(worst, lengths)))
        first = np.r_[True, segment[at_worst[1:]] != segment[at_worst[:-1]]]
        kept.ravel()[candidates[at_worst[first]]] = True
        open_keys = np.zeros(count * n, dtype=bool)
        open_keys[candidates[split]] = True
        open_keys = open_keys.reshape(count, n) & ~kept
    return [np.flatnonzero(kept[i]).astype(np.int64) for i in range(count)]


def reduce_steps(values, max_error: float) -> np.ndarray:
    """Indices to keep of a stepped (CONSTANT interpolation) group, values (n,) or (n, k): a key where the
    held value would be off by more than `max_error` (per component), the first and the last always."""
    values = np.asarray(values, dtype=np.float64)
    values = values.reshape(len(values), -1)
    n = len(values)
    if not np.isfinite(max_error) or max_error < 0:
        raise ValueError(f"max_error must be finite and >= 0, not {max_error!r}")
    if n <= 2:
        return np.arange(n, dtype=np.int64)
    changes = np.flatnonzero(np.abs(np.diff(values, axis=0)).max(axis=1) > max_error) + 1
    if max_error == 0 or not len(changes):  # every change is a key (exact), or nothing changes
        return np.unique(np.concatenate([[0], changes, [n - 1]])).astype(np.int64)
    keep, held = [0], values[0]
    for i in range(1, n - 1):  # drift below the error between changes: held value against each frame
        if np.abs(values[i] - held).max() > max_error:
            keep.append(i)
            held = values[i]
    keep.append(n - 1)
    return np.asarray(keep, dtype=np.int64)


__all__ = ["reduce_keys", "reduce_groups", "reduce_steps"]
