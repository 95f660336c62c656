"""Clips: a skeleton plus per-frame local rotations and translations, in metres, Blender axes.

Conventions inside Courtside (core, Blender side and training alike): right-handed, Z up, metres,
quaternions (w, x, y, z), angles in radians. BVH files (Y up, any unit) are converted once, here.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field, replace

import numpy as np

from . import quat
from .bvh import BVHFile
from .errors import CourtsideError
from .skeleton import Skeleton, forward_kinematics
from .roles import detect_roles
from .units import detect_unit_scale, leg_chains, standing_height, up_axis

COMMON_FPS = (24.0, 25.0, 30.0, 48.0, 50.0, 60.0, 100.0, 120.0, 240.0)

# File axes -> Blender axes: Y-up files as Blender's BVH importer maps them (forward -Z, up Y),
# a +90 degree turn about X: (x, y, z) -> (x, -z, y). Z-up files are taken as they are.
_Y_UP_TO_Z_UP = quat.from_axis_angle(np.array([1.0, 0.0, 0.0]), np.pi / 2)


@dataclass
class Clip:
    name: str
    skeleton: Skeleton
    rotations: np.ndarray  # (F, J, 4) local rotations
    translations: np.ndarray  # (F, J, 3) local translations (rest offsets where not animated)
    fps: float
    source: str = ""
    unit_scale: float = 1.0  # file units * unit_scale = metres
    unit_name: str = "m"
    tpose_frame: int | None = None  # index in the source file of the removed T-pose frame
    roles: dict = field(default_factory=dict)
    mirror_pairs: list = field(default_factory=list)
    mirrored: bool = False
    ball: np.ndarray | None = None  # (F, 3) ball centre, NaN where unknown; None: no ball track
    ball_source: str = "none"  # "joint:<name>", "file:<path>", "object:<name>", "none"

    @property
    def frames(self) -> int:
        return len(self.rotations)

    @property
    def duration(self) -> float:
        return self.frames / self.fps

    @property
    def root_positions(self) -> np.ndarray:
        return self.translations[:, 0]

    def world(self):
        """(global rotations (F, J, 4), global positions (F, J, 3))."""
        return forward_kinematics(self.skeleton.parents, self.rotations, self.translations)

    def world_positions(self) -> np.ndarray:
        return self.world()[1]

    def height(self) -> float:
        """Standing height in metres, from the rest offsets alone (legs straight): the same with or
        without the T-pose frame."""
        return standing_height(self.skeleton, axis=2, legs=leg_chains(self.roles))

    def with_frames(self, index, **changes) -> "Clip":
        ball = None if self.ball is None else self.ball[index]
        return replace(self, rotations=self.rotations[index], translations=self.translations[index], ball=ball,
                       **changes)


def y_up_to_z_up(values: np.ndarray, quaternion: bool = False) -> np.ndarray:
    """The +90 degree turn about X as a component swap: vectors (x, y, z) -> (x, -z, y); for
    quaternions the conjugation q' = C q C^-1 turns the vector part the same way."""
    out = np.empty_like(values)
    k = 1 if quaternion else 0
    if quaternion:
        out[..., 0] = values[..., 0]
    out[..., k] = values[..., k]
    out[..., k + 1] = -values[..., k + 2]
    out[..., k + 2] = values[..., k + 1]
    return out


def snap_fps(fps: float) -> float:
    """1/0.0083333 = 120.0005: snap to a common rate when within 0.05 %."""
    for common in COMMON_FPS:
        if abs(fps - common) <= 5e-4 * common:
            return common
    return fps


UNIT_SCALE_RANGE = (1e-4, 1e4)  # metres per file unit: micrometre-ish to 10 km; anything else is a mistake
_FRAME_BLOCK = 16384  # frames converted per step: temporaries stay a few MB whatever the clip's length


def check_unit_scale(value, what="unit scale", path=None) -> float:
    """A finite number in UNIT_SCALE_RANGE, else a CourtsideError naming `what`."""
    lo, hi = UNIT_SCALE_RANGE
    ok = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)
    if not ok or not np.isfinite(value) or not lo <= value <= hi:
        raise CourtsideError(f"{what} must be a finite number in [{lo:g}, {hi:g}] metres per file unit, "
                             f"got {value!r}", path)
    return float(value)


def clip_from_bvh(bvh: BVHFile, unit_scale: float | None = None, name: str | None = None) -> Clip:
    """Convert a parsed BVH to a Clip in metres and Blender axes (nothing trimmed yet)."""
    skeleton = Skeleton(bvh.names, bvh.parents, bvh.offsets, bvh.tails)
    roles = detect_roles(skeleton)
    axis = up_axis(skeleton, roles.get("head"), [roles.get("left_foot"), roles.get("right_foot")])
    if unit_scale is None:
        height = standing_height(skeleton, axis, legs=leg_chains(roles))
        unit_scale, unit_name = detect_unit_scale(height)
        if unit_name == "auto":  # scaled to a typical height: refuse a skeleton of (nearly) no size
            check_unit_scale(unit_scale, f"the skeleton is {height:g} units tall; the unit scale that makes it "
                                         "1.75 m", bvh.path)
    else:
        unit_scale = check_unit_scale(unit_scale, path=bvh.path)
        unit_name = "user"
    if axis == 0:
        raise CourtsideError("the skeleton stands along the X axis; only Y-up and Z-up files are supported",
                             bvh.path)
    rotations, translations = _local_transforms(bvh, y_up=axis == 1, scale=unit_scale)
    if axis == 1:
        skeleton = skeleton.rotated(_Y_UP_TO_Z_UP)
    skeleton = skeleton.scaled(unit_scale)
    stem = os.path.splitext(os.path.basename(bvh.path))[0]
    return Clip(name=name or stem, skeleton=skeleton, rotations=rotations,
                translations=translations, fps=snap_fps(bvh.fps), source=bvh.path,
                unit_scale=float(unit_scale), unit_name=unit_name)


def _local_transforms(bvh: BVHFile, y_up: bool, scale: float):
    """(rotations (F, J, 4) sign-continuous, translations (F, J, 3) in metres), Blender axes.

    Filled block by block of frames into the two output arrays, so no temporary is clip-sized.
    """
    frames, joints = bvh.frames, len(bvh.names)
    cols = bvh.channel_columns()
    rotations = np.empty((frames, joints, 4))
    translations = np.empty((frames, joints, 3))
    # Joints sharing a rotation order are converted in one call.
    orders: dict[str, list[int]] = {}
    for j in range(joints):
        orders.setdefault(bvh.rotation_order(j), []).append(j)
    order_cols = {order: np.array([[cols[j, 3 + "XYZ".index(a)] for a in order] for j in group])
                  for order, group in orders.items() if order}
    sign = np.ones(joints)
    last = None  # the previous block's last rotations, before their sign flips
    for s in range(0, frames, _FRAME_BLOCK):
        e = min(s + _FRAME_BLOCK, frames)
        motion = bvh.motion[s:e]
        rot = np.empty((e - s, joints, 4))
        trans = np.broadcast_to(bvh.offsets, (e - s, joints, 3)).copy()
        # Position channels replace the offset (as MotionBuilder and Blender's importer read them).
        for axis in range(3):
            animated = np.flatnonzero(cols[:, axis] >= 0)
            trans[:, animated, axis] = motion[:, cols[animated, axis]]
        for order, group in orders.items():
            rot[:, group] = quat.from_euler(np.radians(motion[:, order_cols[order]]), order) if order else quat.identity()
        if y_up:  # conjugate every rotation by the axis change, rotate every translation
            rot = y_up_to_z_up(rot, quaternion=True)
            trans = y_up_to_z_up(trans)
        translations[s:e] = trans * scale
        # quat.make_continuous across blocks: the flips compare each frame with the unflipped previous one.
        previous = np.concatenate([rot[:1] if last is None else last[None], rot[:-1]])
        last = rot[-1].copy()
        flips = np.cumprod(np.where(np.sum(rot * previous, axis=-1) < 0, -1.0, 1.0), axis=0) * sign
        sign = flips[-1]
        rotations[s:e] = rot * flips[..., None]
    return rotations, translations

