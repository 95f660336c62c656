"""The clip library pipeline: mocap file -> Clip ready for the engine, in named stages.

Stages (each error says which): read -> convert (units, axes) -> roles -> ball -> tpose.
Sidecar decisions (roles, unit scale, ball source) override what is detected.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path

from . import roles as roles_mod
from .ball import TRACK_EXTENSIONS, attach_track_file, split_ball_joint
from .bvh import read_bvh
from .clip import Clip, clip_from_bvh
from .errors import CourtsideError
from .positions import POSITION_EXTENSIONS, clip_from_positions, holds_joint_positions, read_positions
from .sidecar import SUFFIX as SIDECAR_SUFFIX, read_sidecar, sidecar_path
from .tpose import detect_tpose, remove_frame

# What core reads (joint positions: core/positions.py); FBX goes through Blender's importer (addon/blender).
MOCAP_EXTENSIONS = (".bvh",) + POSITION_EXTENSIONS
BLENDER_MOCAP_EXTENSIONS = MOCAP_EXTENSIONS + (".fbx",)  # FBX through Blender's own importer


def find_mocap(paths, extensions=MOCAP_EXTENSIONS) -> list[Path]:
    """Mocap files among `paths` (files, or folders searched one level deep), sorted, unique. In a
    folder, an npz / CSV / JSON counts only when it holds joints (not a sidecar, ball track or model)."""
    found = []
    for p in map(Path, paths):
        if p.is_dir():
            found += [c for c in sorted(p.iterdir()) if c.suffix.lower() in extensions and c.is_file()
                      and (c.suffix.lower() not in POSITION_EXTENSIONS
                           or (not c.name.endswith(SIDECAR_SUFFIX) and holds_joint_positions(c)))]
        else:
            found.append(p)
    seen, unique = set(), []
    for p in found:
        key = os.path.realpath(p)
        if key not in seen:
            seen.add(key)
            unique.append(p)
    return unique


def prepare_clip(clip: Clip, sidecar: dict | None = None, remove_tpose: bool = True, sidecar_file=None) -> Clip:
    """Roles, mirror pairs, ball source and T-pose removal for a converted clip."""
    sidecar = sidecar or {}
    detected = roles_mod.detect_roles(clip.skeleton)
    user_roles = sidecar.get("roles") or {}
    unknown = [v for v in user_roles.values() if isinstance(v, str) and v not in clip.skeleton.names]
    if unknown:
        raise CourtsideError(f"sidecar roles name joints that are not in the clip: {', '.join(unknown)}",
                             sidecar_file)
    clip = replace(clip, roles={**detected, **user_roles}, mirror_pairs=roles_mod.mirror_pairs(clip.skeleton.names))
    ball = sidecar.get("ball") or {}
    source = ball.get("source", "auto")
    if source == "joint" or (source == "auto" and "ball" in clip.roles):
        clip = split_ball_joint(clip, ball.get("joint") or clip.roles.get("ball"))
    elif source == "file":
        track = Path(ball.get("file", ""))
        if not track.is_absolute() and clip.source:
            track = Path(clip.source).parent / track
        # The sidecar chose this file: its errors name the sidecar and the field, then the track.
        where = f'field "ball.file" ({track})'
        if track.suffix.lower() not in TRACK_EXTENSIONS:
            raise CourtsideError(f"{where}: a ball track must be one of {', '.join(TRACK_EXTENSIONS)}",
                                 sidecar_file or track)
        try:
            clip = attach_track_file(clip, track)
        except CourtsideError as exc:
            raise CourtsideError(f"{where}: {exc.problem}" + (f" (line {exc.line})" if exc.line else ""),
                                 sidecar_file or track) from None
    elif source == "object":
        clip = replace(clip, ball_source=f"object:{ball.get('object', '')}")
    if remove_tpose:
        frame = detect_tpose(clip)
        if frame is not None:
            clip = remove_frame(clip, frame)
    if clip.frames == 0:
        raise CourtsideError("no motion frames left after removing the T-pose", clip.source)
    return clip


def load_clip(path, *, remove_tpose: bool = True, sidecar_folder=None, use_sidecar: bool = True,
              sidecar: dict | None = None) -> Clip:
    """Read one mocap file into a prepared Clip (errors name the file and the problem). Its sidecar
    is read from beside it (or `sidecar_folder`) unless the caller passes the one it already read."""
    path = Path(path)
    if path.suffix.lower() not in MOCAP_EXTENSIONS:
        raise CourtsideError(f"unsupported file type '{path.suffix}' (core reads {', '.join(MOCAP_EXTENSIONS)})",
                             path)
    side_file = sidecar_path(path, sidecar_folder)
    if sidecar is None and use_sidecar:
        sidecar = read_sidecar(side_file)
    scale = (sidecar or {}).get("unit_scale")
    if path.suffix.lower() in POSITION_EXTENSIONS:
        data = read_positions(path)
        if ((sidecar or {}).get("ball") or {}).get("source") == "none":
            data = replace(data, ball=None)  # the user chose the ball reconstructed from the hands
        clip = clip_from_positions(data, unit_scale=scale)
    else:
        clip = clip_from_bvh(read_bvh(path), unit_scale=scale)
    return prepare_clip(clip, sidecar, remove_tpose, side_file)


@dataclass
class ClipSummary:
    path: str
    frames: int
    fps: float
    joints: int
    unit_scale: float
    unit_name: str
    tpose_frame: int | None
    height_m: float
    roles: dict
    mirror_pairs: list
    ball_source: str

    @property
    def duration(self) -> float:
        return self.frames / self.fps

    def to_json(self) -> dict:
        return {"path": self.path, "frames": self.frames, "fps": self.fps, "duration": round(self.duration, 4),
                "joints": self.joints, "unit_scale": self.unit_scale, "unit": self.unit_name,
                "tpose_frame": self.tpose_frame, "height_m": round(self.height_m, 4), "roles": self.roles,
                "mirror_pairs": [list(p) for p in self.mirror_pairs], "ball_source": self.ball_source}


def summarize(clip: Clip, path=None) -> ClipSummary:
    return ClipSummary(path=os.fspath(path or clip.source), frames=clip.frames, fps=clip.fps,
                       joints=len(clip.skeleton), unit_scale=clip.unit_scale, unit_name=clip.unit_name,
                       tpose_frame=clip.tpose_frame, height_m=clip.height(), roles=clip.roles,
                       mirror_pairs=clip.mirror_pairs, ball_source=clip.ball_source)


def format_table(summaries: list[ClipSummary]) -> str:
    """The library summary printed by the command line."""
    header = f"{'clip':<14} {'frames':>7} {'fps':>6} {'seconds':>8} {'joints':>6} {'height m':>8} {'T-pose':>6}  ball"
    rows = [header, "-" * len(header)]
    for s in summaries:
        rows.append(f"{Path(s.path).stem:<14} {s.frames:>7} {s.fps:>6g} {s.duration:>8.2f} {s.joints:>6} "
                    f"{s.height_m:>8.3f} {('-' if s.tpose_frame is None else s.tpose_frame):>6}  {s.ball_source}")
    total = sum(s.duration for s in summaries)
    rows.append(f"{len(summaries)} clips, {total:.1f} s ({total / 60:.2f} min) of motion")
    return "\n".join(rows)
