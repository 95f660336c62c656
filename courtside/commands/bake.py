"""`courtside bake`: control presets times style seeds, synthesised and written as UsdSkel files.

Every (preset, seed) pair is one take named `<preset>_seed<N>`, written to `<out>/<take>.usda`
(or .usdc); with `--single FILE` all takes go into one file as the variants of its `clip` variant
set instead. Runs without Blender (core + usd-core), with a progress bar on stderr.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .synthesize import DEFAULT_MODEL

NAME = "bake"
HELP = "Synthesise control presets x style seeds with a network and write them as USD files"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--controls", nargs="+", metavar="PRESET",
                        help="control presets (names in presets/controls or .json files; default: every shipped one)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0], metavar="N", help="noise seeds (default 0)")
    parser.add_argument("--style", default="lively", metavar="NAME",
                        help="style preset whose amplitude and blending the seeds use (default lively)")
    parser.add_argument("--amplitude", type=float, help="noise amplitude instead of the style's")
    parser.add_argument("--model", default=str(DEFAULT_MODEL), metavar="BUNDLE", help="model bundle (.npz)")
    parser.add_argument("--seconds", type=float, help="length of every take (default: each preset's duration)")
    parser.add_argument("--out", type=Path, default=Path("courtside_bake"), metavar="DIR",
                        help="output folder (default ./courtside_bake)")
    parser.add_argument("--single", type=Path, metavar="FILE.usd",
                        help="write every take into this one file, as variants")
    parser.add_argument("--format", choices=("usda", "usdc"), default="usda", help="file format (default usda)")
    parser.add_argument("--up-axis", choices=("Z", "Y"), default="Z", help="the USD files' up axis")
    parser.add_argument("--overwrite", action="store_true", help="replace existing files")
    parser.add_argument("--user-presets", metavar="DIR", help="folder with user presets (controls/, styles/)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, print only errors")


def _fail(message: str, code: int = 1) -> int:
    print(f"courtside bake: {message}", file=sys.stderr)
    return code


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from addon.core.bundle import load_bundle
    from addon.core.control_curves import control_presets, load_control_preset
    from addon.core.errors import CourtsideError
    from addon.core.features import FPS
    from addon.core.names import file_in
    from addon.core.styles import Style, get_style
    from addon.core.synthesis import synthesize
    from addon.exporters.usd_skel import write_usd

    if args.amplitude is not None and not 0.0 <= args.amplitude <= 3.0:
        return _fail("--amplitude must be in [0, 3]", 2)
    if args.seconds is not None and not 0 < args.seconds <= 3600:
        return _fail("--seconds must be in (0, 3600]", 2)
    user = Path(args.user_presets) if args.user_presets else None
    try:
        names = args.controls or sorted(control_presets())
        curves = [load_control_preset(n, user / "controls" if user else None) for n in names]
        base = get_style(args.style, user / "styles" if user else None)
        if args.amplitude is not None:
            base = Style(base.name, base.seed, args.amplitude, base.blending, base.description)
        jobs = [(c, base.with_seed(seed)) for c in curves for seed in args.seeds]
        # A preset's name is data ("../../x", "/abs"): one safe file name each, checked to stay in --out.
        targets = [file_in(args.out, c.name, f"_seed{s.seed}.{args.format}", fallback="controls") for c, s in jobs]
        # Refused before any synthesis runs (write_usd checks again, but only after the work is done).
        if args.single is None:
            clash = next((t for t in targets if t.exists()), None)
            if clash is not None and not args.overwrite:
                raise CourtsideError("exists; pass --overwrite to replace it", clash)
            if len({str(t).casefold() for t in targets}) != len(targets):  # one file on macOS / Windows
                raise CourtsideError("two takes would get the same file name (a preset or a seed is repeated)")
            args.out.mkdir(parents=True, exist_ok=True)
        elif args.single.exists() and not args.overwrite:
            raise CourtsideError("exists; pass --overwrite to replace it", args.single)
        bundle = load_bundle(args.model)
    except CourtsideError as exc:
        return _fail(str(exc))
    except OSError as exc:
        return _fail(f"{exc.filename or args.out}: {exc.strerror or exc}")

    started = time.perf_counter()
    total_frames = sum(max(int(round((args.seconds or c.duration) * FPS)), 1) for c, _ in jobs)
    takes, written = [], []
    with tqdm(total=total_frames, unit="frame", disable=args.quiet, file=sys.stderr, desc="baking") as bar:
        try:
            for (c, style), target in zip(jobs, targets):
                bar.set_postfix_str(f"{c.name} seed {style.seed}")
                done = [0]

                def progress(frame, _total, done=done):
                    bar.update(frame - done[0])
                    done[0] = frame

                take = synthesize(bundle, c, args.seconds or c.duration, style, name=target.stem,
                                  progress=progress).take
                bar.update(take.frames - done[0])
                if args.single is None:
                    written.append(write_usd(target, [take], up_axis=args.up_axis, overwrite=args.overwrite))
                else:
                    takes.append(take)
            if args.single is not None:
                written.append(write_usd(args.single, takes, up_axis=args.up_axis, overwrite=args.overwrite))
        except CourtsideError as exc:
            bar.close()
            return _fail(str(exc))
    seconds = time.perf_counter() - started
    if not args.quiet:
        for path in written:
            print(f"{path}  ({Path(path).stat().st_size / 1024:,.0f} KiB)")
        print(f"{len(jobs)} takes ({total_frames / FPS:.1f} s of motion) in {seconds:.1f} s")
    return 0
