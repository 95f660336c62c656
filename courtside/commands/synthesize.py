"""`courtside synthesize --controls PRESET --seconds S --out FILE.bvh`: headless motion from a network.

A control preset (`presets/controls/*.json` or a file, `core.control_curves`) drives one character
through `core.runtime.controller.Controller` at 30 Hz; the motion is written as BVH (Y up, metres, the
character's skeleton) with the ball as a second ROOT joint `Ball` that has only position channels,
so Blender's BVH importer reads it as an armature plus a ball bone and Courtside's own reader reads
it back as a clip whose ball track is `joint:Ball`. The same preset, model, skeleton and seed give
the same file, byte for byte.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from addon.core import quat
from addon.core.atomic import write_atomic
from addon.core.bundle import load_bundle
from addon.core.bvh import format_bvh
from addon.core.control_curves import load_control_preset
from addon.core.runtime.metrics import foot_skating
from addon.core.runtime.rig import skeleton_for_bundle
from addon.core.runtime.settings import ControllerSettings
from addon.core.errors import CourtsideError
from addon.core.presets import shipped_folder
from addon.core.features import FPS
from addon.core.styles import Style, get_style
from addon.core.synthesis import synthesize

NAME = "synthesize"
HELP = "Drive a character with a trained network from a control preset and write the motion as BVH"
DEFAULT_MODEL = shipped_folder("models") / "default.npz"
BALL_JOINT = "Ball"


def add_arguments(parser):
    parser.add_argument("--controls", required=True, metavar="PRESET",
                        help="control preset name (presets/controls) or a .json file")
    parser.add_argument("--model", default=str(DEFAULT_MODEL), metavar="BUNDLE",
                        help="model bundle (.npz); default presets/models/default.npz")
    parser.add_argument("--skeleton", metavar="BVH", help="a BVH of the character (default: the bundle's "
                        "own skeleton, or one of its training clips)")
    parser.add_argument("--style", metavar="NAME", help="style preset (presets/styles) or a .json file")
    parser.add_argument("--seed", type=int, help="noise seed (with --amplitude, instead of --style)")
    parser.add_argument("--amplitude", type=float, help="noise amplitude in latent standard deviations (0 = none)")
    parser.add_argument("--seconds", type=float, help="length of the motion (default: the preset's duration)")
    parser.add_argument("--out", required=True, metavar="FILE.bvh", help="the BVH file to write")
    parser.add_argument("--user-presets", metavar="DIR", help="folder with user presets (controls/, styles/)")
    parser.add_argument("--no-ik", action="store_true", help="no foot locking")
    parser.add_argument("--root-follow", type=float, metavar="K",
                        help="share (0..1) of the gap to the commanded velocity the root closes each frame "
                             f"(default {ControllerSettings.root_follow}; 0: the network's own root motion)")
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors")


def _style(args) -> Style:
    user = Path(args.user_presets) / "styles" if args.user_presets else None
    if args.style and (args.seed is not None or args.amplitude is not None):
        raise ValueError("give --style or --seed / --amplitude, not both")
    if args.style:
        return get_style(args.style, user)
    if args.amplitude is not None and not 0.0 <= args.amplitude <= 3.0:
        raise ValueError("--amplitude must be in [0, 3]")
    return Style(name="custom", seed=args.seed or 0, amplitude=args.amplitude or 0.0)


# -- BVH ---------------------------------------------------------------------------------------------

def _z_up_to_y_up(v: np.ndarray, quaternion: bool = False) -> np.ndarray:
    """Inverse of core.clip.y_up_to_z_up: (x, y, z) -> (x, z, -y), vectors or quaternion vector parts."""
    out = np.empty_like(v)
    k = 1 if quaternion else 0
    if quaternion:
        out[..., 0] = v[..., 0]
    out[..., k] = v[..., k]
    out[..., k + 1] = v[..., k + 2]
    out[..., k + 2] = -v[..., k + 1]
    return out


def euler_zyx_degrees(q: np.ndarray) -> np.ndarray:
    """(..., 3) angles in degrees for BVH channels `Zrotation Yrotation Xrotation` (R = Rz Ry Rx)."""
    m = quat.to_matrix(quat.normalize(q))
    sy = np.clip(-m[..., 2, 0], -1.0, 1.0)
    y = np.arcsin(sy)
    z = np.arctan2(m[..., 1, 0], m[..., 0, 0])
    x = np.arctan2(m[..., 2, 1], m[..., 2, 2])
    gimbal = np.abs(sy) > 1 - 1e-9  # cos(y) = 0: put the whole turn on z
    z = np.where(gimbal, np.arctan2(-m[..., 0, 1], m[..., 1, 1]), z)
    x = np.where(gimbal, 0.0, x)
    return np.degrees(np.stack([z, y, x], axis=-1))


def motion_bvh(skeleton, rotations: np.ndarray, root_translation: np.ndarray, ball: np.ndarray | None,
               fps: float = FPS) -> str:
    """BVH text (Y up, metres) of a Courtside motion: local rotations (F, J, 4), root translation
    (F, 3), ball centres (F, 3) as the position-only ROOT joint `Ball`."""
    frames, joints = rotations.shape[:2]
    names, parents = list(skeleton.names), [int(p) for p in skeleton.parents]
    offsets = _z_up_to_y_up(skeleton.offsets)
    tails = _z_up_to_y_up(skeleton.tails)
    rot = euler_zyx_degrees(_z_up_to_y_up(rotations, quaternion=True))  # (F, J, 3)
    channels, columns = [], []
    for j in range(joints):
        if parents[j] < 0:
            channels.append(["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"])
            columns += [_z_up_to_y_up(root_translation), rot[:, j]]
        else:
            channels.append(["Zrotation", "Yrotation", "Xrotation"])
            columns.append(rot[:, j])
    if ball is not None:
        if BALL_JOINT in names:
            raise CourtsideError(f"the skeleton already has a joint named '{BALL_JOINT}'")
        names.append(BALL_JOINT)
        parents.append(-1)
        offsets = np.vstack([offsets, np.zeros(3)])
        tails = np.vstack([tails, [0.0, 0.24, 0.0]])  # a bone one ball diameter long, pointing up
        channels.append(["Xposition", "Yposition", "Zposition"])
        columns.append(_z_up_to_y_up(ball))
    motion = np.concatenate(columns, axis=1)
    return format_bvh(names, parents, offsets, channels, motion, 1.0 / fps, tails)


def write_motion_bvh(path, skeleton, rotations, root_translation, ball, fps: float = FPS) -> int:
    text = motion_bvh(skeleton, rotations, root_translation, ball, fps).encode("utf-8")
    path = Path(path)
    write_atomic(path, lambda f: f.write(text))
    return len(text)


def run(args) -> int:
    try:
        style = _style(args)
    except ValueError as exc:
        print(f"courtside synthesize: {exc}", file=sys.stderr)
        return 2
    except CourtsideError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    try:
        controls_dir = Path(args.user_presets) / "controls" if args.user_presets else None
        curves = load_control_preset(args.controls, controls_dir)
        seconds = args.seconds if args.seconds is not None else curves.duration
        if not 0 < seconds <= 3600:
            print("courtside synthesize: --seconds must be in (0, 3600]", file=sys.stderr)
            return 2
        if args.root_follow is not None and not 0.0 <= args.root_follow <= 1.0:  # (NaN fails too)
            print("courtside synthesize: --root-follow must be in [0, 1]", file=sys.stderr)
            return 2
        model = Path(args.model)
        if not model.is_file() and model == DEFAULT_MODEL:
            raise CourtsideError("the default network is not there; train one (courtside train) and pass --model",
                                 model)
        bundle = load_bundle(model)
        skeleton = skeleton_for_bundle(bundle, args.skeleton)
        settings = ControllerSettings(foot_ik=not args.no_ik)
        if args.root_follow is not None:
            settings.root_follow = args.root_follow
        result = synthesize(bundle, curves, seconds, style, skeleton, settings)
        take = result.take
        size = write_motion_bvh(args.out, skeleton, take.rotations, take.translations[:, 0], take.ball)
    except CourtsideError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if not args.quiet:
        frames = take.frames
        travelled = float(np.linalg.norm(np.diff(take.translations[:, 0, :2], axis=0), axis=-1).sum())
        print(f"{args.out}: {frames} frames at {FPS:g} fps ({frames / FPS:.2f} s), {len(skeleton)} joints + Ball, "
              f"{size / 1024:.0f} KiB")
        print(f"  controls {curves.name}, style {style.name} (seed {style.seed}, amplitude {style.amplitude:g}), "
              f"model {model.name}")
        print(f"  travelled {travelled:.2f} m, ball free {result.ball_free.mean() * 100:.0f} % of frames, "
              f"lowest ball {take.ball[:, 2].min():.3f} m, foot skating {foot_skating(result.feet):.3f} m/s")
        print(f"  {result.seconds_per_frame * 1e3:.2f} ms per frame")
    return 0

