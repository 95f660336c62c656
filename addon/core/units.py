"""Unit and up-axis detection from a skeleton's standing height."""
from __future__ import annotations

import numpy as np

from .skeleton import Skeleton

# Candidate units, file unit -> metres. CMU's MotionBuilder BVH uses inches / 0.45 (its ASF scale).
KNOWN_UNITS = {
    "m": 1.0,
    "dm": 0.1,
    "cm": 0.01,
    "mm": 0.001,
    "in": 0.0254,
    "ft": 0.3048,
    "cmu": 0.0254 / 0.45,
}
TYPICAL_HEIGHT_M = 1.75
PLAUSIBLE_HEIGHT_M = (1.0, 2.4)


def up_axis(skeleton: Skeleton, head: str | None = None, feet: list[str] | None = None) -> int:
    """Index (0 x, 1 y, 2 z) of the axis the rest pose stands along.

    From the feet to the head when those joints are known (a T-pose's arm span can exceed its
    height), else the axis of largest extent.
    """
    rest = skeleton.rest_positions()
    if head in skeleton.names and feet and all(f in skeleton.names for f in feet):
        up = rest[skeleton.index(head)] - np.mean([rest[skeleton.index(f)] for f in feet], axis=0)
        return int(np.argmax(np.abs(up)))
    pts = skeleton.rest_points()
    return int(np.argmax(pts.max(axis=0) - pts.min(axis=0)))


def standing_height(skeleton: Skeleton, axis: int | None = None) -> float:
    """Rest-pose extent along the up axis, End Sites included: the floor to the top of the head."""
    axis = up_axis(skeleton) if axis is None else axis
    pts = skeleton.rest_points()[:, axis]
    return float(pts.max() - pts.min())


def detect_unit_scale(height_in_file_units: float) -> tuple[float, str]:
    """(scale to metres, unit name): the known unit that gives the most typical human height.

    Falls back to scaling to the typical height ("auto") when no known unit is plausible, for
    example a child or a creature, so the result is always usable and the caller can override it.
    """
    if not np.isfinite(height_in_file_units) or height_in_file_units <= 0:
        return 1.0, "m"
    best = None
    for name, scale in KNOWN_UNITS.items():
        h = height_in_file_units * scale
        if PLAUSIBLE_HEIGHT_M[0] <= h <= PLAUSIBLE_HEIGHT_M[1]:
            err = abs(np.log(h / TYPICAL_HEIGHT_M))
            if best is None or err < best[0]:
                best = (err, scale, name)
    if best is None:
        return TYPICAL_HEIGHT_M / height_in_file_units, "auto"
    return best[1], best[2]
