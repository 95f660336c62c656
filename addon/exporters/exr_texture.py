"""A Take as an EXR bone texture: one row per frame, one column per bone, float32, lossless.

For game engines and shaders that play animation from a texture (vertex animation, crowds): the
row index is the frame, the column index the bone, and each pixel holds the bone's position and
rotation. Layer 2: talks to the OpenEXR package and `core`, never to bpy; OpenEXR is imported
only when a function runs.

Channels (all FLOAT, ZIP compression, so what is written reads back bit for bit):
    P.R P.G P.B          position, metres, Z up (world, or local translation with space="local")
    Q.R Q.G Q.B Q.A      rotation quaternion x, y, z, w (world rotation, or local)
Header: courtside:boneNames (string vector), fps (float), framesPerSecond (rational),
frameStart = 0, frameEnd = F - 1, courtside:space, courtside:quaternion = "xyzw",
courtside:takeName, courtside:parents (string vector of parent indices, -1 for a root).
Row 0 is the first frame (the file's first scanline, the top of the image in most viewers).
"""
from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from ..core.atomic import write_atomic
from ..core.errors import CourtsideError
from ..core.take import Take

EXR_EXTENSIONS = (".exr",)
SPACES = ("world", "local")
POSITION_CHANNELS = ("P.R", "P.G", "P.B")
ROTATION_CHANNELS = ("Q.R", "Q.G", "Q.B", "Q.A")  # x, y, z, w
_XYZW = [1, 2, 3, 0]  # w x y z -> x y z w
_WXYZ = [3, 0, 1, 2]  # x y z w -> w x y z


@dataclass
class BoneTexture:
    """A bone texture read back: rows are frames, columns bones; rotations in w, x, y, z."""

    names: tuple[str, ...]
    fps: float
    frame_start: int
    frame_end: int
    space: str
    positions: np.ndarray  # (F, J, 3) float32
    rotations: np.ndarray  # (F, J, 4) float32, w x y z
    parents: tuple[int, ...] | None = None
    take_name: str | None = None

    @property
    def frames(self) -> int:
        return len(self.positions)


def _openexr():
    try:
        import OpenEXR
    except ImportError as exc:
        raise CourtsideError(f"EXR export needs the OpenEXR Python package ({exc})") from None
    return OpenEXR


def bone_arrays(take: Take, space: str = "world") -> tuple[np.ndarray, np.ndarray]:
    """(positions (F, J, 3), rotations (F, J, 4) w x y z) as float32: what a texture stores."""
    if space == "world":
        rot, pos = take.world()
    else:
        rot, pos = take.rotations, take.translations
    return np.asarray(pos, dtype=np.float32), np.asarray(rot, dtype=np.float32)


def write_bone_texture(path, take: Take, *, overwrite: bool = False, space: str = "world") -> Path:
    """Write `take` as a bone texture (atomic; errors are CourtsideErrors naming the file)."""
    OpenEXR = _openexr()
    path = Path(path)
    if path.suffix.lower() not in EXR_EXTENSIONS:
        raise CourtsideError(f"a bone texture must end in .exr, not '{path.suffix}'", path)
    if space not in SPACES:
        raise CourtsideError(f"space must be one of {', '.join(SPACES)}, not {space!r}", path)
    try:
        take.validate()
    except CourtsideError as exc:
        raise CourtsideError(exc.problem, path) from None
    if path.exists() and not overwrite:
        raise CourtsideError("the file exists; pass overwrite=True to replace it", path)
    pos, rot = bone_arrays(take, space)
    rot = rot[..., _XYZW]
    # OpenEXR's bindings read a channel's buffer as if it were C-contiguous: a strided view (a
    # slice of the last axis) is written scrambled, without an error. Copy each channel.
    channels = {name: np.ascontiguousarray(pos[..., k]) for k, name in enumerate(POSITION_CHANNELS)}
    channels.update({name: np.ascontiguousarray(rot[..., k]) for k, name in enumerate(ROTATION_CHANNELS)})
    rate = Fraction(float(take.fps)).limit_denominator(1001)
    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        "courtside:boneNames": list(take.skeleton.names),
        "courtside:parents": [str(int(p)) for p in take.skeleton.parents],
        "courtside:takeName": str(take.name),
        "courtside:space": space,
        "courtside:quaternion": "xyzw",
        "courtside:layout": "rows = frames (row 0 = frameStart), columns = bones (courtside:boneNames order)",
        "fps": float(take.fps),
        "framesPerSecond": rate,  # EXR's standard rational attribute (the bindings take a Fraction)
        "frameStart": 0,
        "frameEnd": int(take.frames - 1),
    }
    try:
        image = OpenEXR.File(header, channels)
        write_atomic(path, image.write)
    except (RuntimeError, ValueError, TypeError) as exc:  # the bindings' own failures
        raise CourtsideError(f"OpenEXR could not write the file ({exc})", path) from None
    return path


def read_bone_texture(path) -> BoneTexture:
    """Read a bone texture written by `write_bone_texture` (errors name the file)."""
    OpenEXR = _openexr()
    path = Path(path)
    if not path.is_file():
        raise CourtsideError("no such bone texture", path)
    try:
        image = OpenEXR.File(str(path), separate_channels=True)
        header, channels = image.header(), image.channels()
    except Exception as exc:  # the bindings raise RuntimeError / OpenEXR.error on a bad file
        raise CourtsideError(f"cannot read the EXR file ({exc})", path) from None
    missing = [c for c in POSITION_CHANNELS + ROTATION_CHANNELS if c not in channels]
    if missing or "courtside:boneNames" not in header:
        raise CourtsideError("not a Courtside bone texture (missing "
                             f"{', '.join(missing) or 'courtside:boneNames'})", path)
    if header.get("courtside:quaternion", "xyzw") != "xyzw":
        raise CourtsideError(f"unknown quaternion order {header['courtside:quaternion']!r}", path)
    pos = np.stack([channels[c].pixels for c in POSITION_CHANNELS], axis=-1).astype(np.float32, copy=False)
    rot = np.stack([channels[c].pixels for c in ROTATION_CHANNELS], axis=-1).astype(np.float32, copy=False)
    names = tuple(header["courtside:boneNames"])
    if pos.shape[1] != len(names):
        raise CourtsideError(f"the texture is {pos.shape[1]} columns wide but names {len(names)} bones", path)
    parents = header.get("courtside:parents")
    return BoneTexture(names=names, fps=float(header.get("fps", 0.0)), frame_start=int(header.get("frameStart", 0)),
                       frame_end=int(header.get("frameEnd", len(pos) - 1)), space=str(header.get("courtside:space", "world")),
                       positions=pos, rotations=np.ascontiguousarray(rot[..., _WXYZ]),
                       parents=None if parents is None else tuple(int(p) for p in parents),
                       take_name=header.get("courtside:takeName"))


__all__ = ["BoneTexture", "write_bone_texture", "read_bone_texture", "bone_arrays", "EXR_EXTENSIONS"]
