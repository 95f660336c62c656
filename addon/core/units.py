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


def leg_chains(roles: dict) -> list[tuple[str, str]]:
    """(upper leg, foot) joint names per side, from detected bone roles (`core.roles`)."""
    return [(roles[f"{side}_upper_leg"], roles[f"{side}_foot"]) for side in ("left", "right")
            if isinstance(roles.get(f"{side}_upper_leg"), str) and isinstance(roles.get(f"{side}_foot"), str)]


def standing_height(skeleton: Skeleton, axis: int | None = None, legs=None) -> float:
    """Floor to the top of the head, from the rest offsets alone, End Sites included.

    Without `legs`, the rest pose's extent along the up axis. With `legs` ((upper leg, foot) joint
    names, see `leg_chains`) the legs count straight: hip to ankle is the sum of the bone lengths
    between them, so a rest pose with splayed legs (CMU's) stands at its full height, the height of
    its straight-legged T-pose frame, and a clip reports one height with or without that frame. The
    tallest leg wins (from the head's top to the lowest rest point under its ankle).
    """
    axis = up_axis(skeleton) if axis is None else axis
    points = skeleton.rest_points()
    extent = float(points[:, axis].max() - points[:, axis].min())
    rest = skeleton.rest_positions()
    best = None
    for hip_name, foot_name in legs or ():
        if hip_name not in skeleton.names or foot_name not in skeleton.names:
            continue
        hip, foot = skeleton.index(hip_name), skeleton.index(foot_name)
        chain, j = [], foot
        while j >= 0 and j != hip:
            chain.append(j)
            j = int(skeleton.parents[j])
        if j != hip or not chain:
            continue  # the foot is not below that hip
        up = 1.0 if rest[hip, axis] >= rest[foot, axis] else -1.0
        heights = up * points[:, axis]
        leg = float(sum(np.linalg.norm(skeleton.offsets[k]) for k in chain))
        below = _subtree_points(skeleton, foot, rest)
        ankle_to_floor = float(up * rest[foot, axis] - (up * below[:, axis]).min())
        height = float(heights.max()) - (up * rest[hip, axis] - leg - ankle_to_floor)
        best = height if best is None else max(best, height)
    return extent if best is None else best


def _subtree_points(skeleton: Skeleton, joint: int, rest: np.ndarray) -> np.ndarray:
    """Rest positions of `joint`, its descendants and their End Sites."""
    inside = np.zeros(len(skeleton.parents), dtype=bool)
    inside[joint] = True
    for j, p in enumerate(skeleton.parents):  # parents come before children
        if p >= 0 and inside[p]:
            inside[j] = True
    tails = skeleton.tails[inside]
    has_tail = ~np.isnan(tails[:, 0])
    return np.concatenate([rest[inside], rest[inside][has_tail] + tails[has_tail]])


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
