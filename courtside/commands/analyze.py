"""`courtside analyze PATH... [--plot DIR]`: contacts, ball, labels and local phases, headless."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from addon.core.analysis import analyze_clip, sidecar_with_analysis
from addon.core.contacts import CONTACT_BONES, ContactSettings
from addon.core.errors import CourtsideError
from addon.core.labels import format_statistics, label_statistics
from addon.core.library import find_mocap, load_clip
from addon.core.names import file_in
from addon.core.sidecar import folder_is_writable, new_sidecar, read_sidecar, sidecar_path, write_sidecar

NAME = "analyze"
LONG_CLIP_FRAMES = 50_000
HELP = "Contacts, ball reconstruction, action labels and local phases for mocap files; writes sidecars"


def add_arguments(parser):
    parser.add_argument("paths", nargs="+", metavar="PATH", help="BVH or joint-position (npz, CSV, JSON) files, or folders of them")
    parser.add_argument("--plot", metavar="DIR", type=Path, help="write a PNG per clip into DIR")
    parser.add_argument("--sidecar-dir", metavar="DIR", type=Path,
                        help="keep sidecars in DIR instead of next to the mocap (for read-only folders)")
    parser.add_argument("--dry-run", action="store_true", help="analyse and print, write no sidecar")
    thresholds = parser.add_argument_group("contact thresholds (for every clip of this run; default: the reference)")
    for name, default in ContactSettings().to_json().items():
        thresholds.add_argument(f"--{name.replace('_', '-')}", dest=f"contact_{name}", type=float, metavar="X",
                                help=f"default {default:g}")


def _analyze_one(path: Path, args):
    side_file = sidecar_path(path, args.sidecar_dir)
    if not args.dry_run and not folder_is_writable(side_file.parent):
        raise CourtsideError(f"cannot write the sidecar: {side_file.parent} is read-only "
                             "(use --sidecar-dir DIR, or --dry-run)", path)
    sidecar = read_sidecar(side_file) or new_sidecar(path)
    clip = load_clip(path, sidecar_folder=args.sidecar_dir, sidecar=sidecar)
    settings = _contact_settings(args, sidecar)
    long_clip = clip.frames > LONG_CLIP_FRAMES  # minutes of work: say which stage is running
    progress = (lambda stage: print(f"{clip.name}: {stage} ...", file=sys.stderr, flush=True)) if long_clip else None
    analysis = analyze_clip(clip, sidecar, settings, progress=progress)
    if not args.dry_run:
        write_sidecar(side_file, sidecar_with_analysis(sidecar, analysis, settings))
    if args.plot:
        from ..plots import plot_analysis

        plot_analysis(analysis, file_in(args.plot, clip.name, ".png", fallback="clip"))
    return analysis, side_file


def _contact_settings(args, sidecar) -> ContactSettings:
    """The sidecar's thresholds, with the ones given on the command line on top."""
    stored = ContactSettings.from_json((sidecar.get("contacts") or {}).get("settings")).to_json()
    given = {name: getattr(args, f"contact_{name}") for name in stored if getattr(args, f"contact_{name}") is not None}
    return ContactSettings.from_json({**stored, **given})


def _report(analysis, side_file, args) -> str:
    clip = analysis.clip
    freqs = []
    for b, bone in enumerate(CONTACT_BONES):
        if analysis.phases is None:
            break
        active = analysis.phases.amplitude[:, b] > 0
        f = float(np.median(analysis.phases.frequency[active, b])) if active.any() else 0.0
        freqs.append(f"{bone} {f:.2f}")
    sol = analysis.ball_solution
    ball = (clip.ball_source if sol is None else
            f"reconstructed {100 * sol.solved_fraction:.0f}% "
            f"({sum(k == 'release' for _, k, _ in sol.events)} dribbles, {sum(k == 'shot' for _, k, _ in sol.events)} shots)")
    lines = [f"{clip.name}: {clip.frames} frames, ball {ball}",
             f"  phase Hz: {', '.join(freqs)}" if freqs else f"  phases: missing ({analysis.phases_missing})",
             "  labels: " + ", ".join(f"{s.label} {s.start}-{s.end}" for s in analysis.segments[:12])
             + (" ..." if len(analysis.segments) > 12 else "")]
    lines += [f"  note: {n}" for n in analysis.notes]
    if not args.dry_run:
        lines.append(f"  sidecar: {side_file}")
    return "\n".join(lines)


def run(args) -> int:
    paths = find_mocap(args.paths)
    if not paths:
        print("courtside analyze: no mocap files found in " + ", ".join(map(str, args.paths)), file=sys.stderr)
        return 1
    if args.sidecar_dir:
        args.sidecar_dir.mkdir(parents=True, exist_ok=True)
    failed, stats = 0, []
    start = time.perf_counter()
    for path in paths:
        try:
            analysis, side_file = _analyze_one(path, args)
        except CourtsideError as exc:
            failed += 1
            print(f"error: {exc}", file=sys.stderr)
            continue
        stats.append((analysis.label_values, analysis.clip.fps))
        print(_report(analysis, side_file, args))
    if stats:
        print()
        print(format_statistics(label_statistics(stats)))
    print(f"\n{len(paths) - failed} of {len(paths)} clips analysed in {time.perf_counter() - start:.1f} s"
          + (f", plots in {args.plot}" if args.plot else ""))
    return 1 if failed else 0
