"""Joint-position mocap onto the training skeleton: `python -m training.positions_library`.

One dataset needs one skeleton (the network poses one rig), so mocap captured on another skeleton,
such as the ballplay clips (53 joint centres with a tracked ball), is retargeted onto the skeleton
of a library BVH first and written as BVH clips the dataset builder reads beside the others:

- each file is read as a Clip (`core.positions`, rotations that give the positions back) with its
  ball track (the `ball` array of an npz, else none);
- contacts for the retarget's IK: feet measured on the motion; hands from the file's own hand-ball
  flag where it has one (the hand whose palm is nearer the ball), else measured from the ball;
- `core.retarget.retarget` moves it onto the target skeleton (foot pins, ball kept in the palm);
- the result is written at its own frame rate with the ball as the position-only `Ball` root, which
  `core.library` reads back as the clip's tracked ball (so the solver is not needed for it).

    python -m training.positions_library ../shared/data/ballplay --skeleton ../shared/data/cmu/06_01.bvh \\
        --out runs/ballplay_cmu

Names are reduced to one safe path component; nothing is written beside the source files.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from addon.core.errors import CourtsideError
from addon.core.library import load_clip
from addon.core.names import safe_component
from addon.core.positions import POSITION_EXTENSIONS
from addon.core.retarget import retarget
from addon.core.take import Take, measured_take

def positions_take(path: Path) -> Take:
    """A positions file as a take with its ball and the contacts the retarget's IK follows."""
    clip = load_clip(path)
    return measured_take(clip, _contact_flag(path, clip.frames))


def _contact_flag(path: Path, frames: int) -> np.ndarray | None:
    if path.suffix.lower() != ".npz":
        return None
    with np.load(path, allow_pickle=False) as archive:
        if "contact" not in archive.files:
            return None
        flag = np.asarray(archive["contact"]).reshape(-1)
    if len(flag) != frames or not np.isfinite(flag.astype(float)).all():
        raise CourtsideError(f"contact has {len(flag)} values for {frames} frames (or non-finite ones)", path)
    return flag.astype(bool)


def convert(sources: list[Path], skeleton_bvh: Path, out: Path, overwrite: bool = False, progress=print) -> list[Path]:
    from courtside.commands.synthesize import write_motion_bvh

    target = load_clip(skeleton_bvh).skeleton
    root = int(np.flatnonzero(np.asarray(target.parents) < 0)[0])
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for i, path in enumerate(sources):
        dest = out / f"{safe_component(path.stem)}.bvh"
        if dest.exists() and not overwrite:
            raise CourtsideError(f"{dest} exists (--overwrite to replace it)")
        moved = retarget(positions_take(path), target).take
        write_motion_bvh(dest, target, moved.rotations, moved.translations[:, root], moved.ball, moved.fps)
        written.append(dest)
        progress(f"{i + 1}/{len(sources)} {path.name} -> {dest.name} ({moved.frames} frames at {moved.fps:g} fps)")
    return written


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m training.positions_library", description=__doc__.split("\n")[0])
    parser.add_argument("sources", nargs="+", type=Path, help="positions files (.npz / .csv / .json) or folders of them")
    parser.add_argument("--skeleton", required=True, type=Path, help="a BVH of the training library (its skeleton)")
    parser.add_argument("--out", required=True, type=Path, help="folder for the BVH clips")
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args(argv)
    files = []
    for s in args.sources:
        files += sorted(p for p in s.iterdir() if p.suffix.lower() in POSITION_EXTENSIONS) if s.is_dir() else [s]
    if not files:
        print("error: no positions files given", file=sys.stderr)
        return 2
    try:
        convert(files, args.skeleton, args.out, args.overwrite)
    except CourtsideError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
