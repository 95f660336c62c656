"""`courtside import PATH...`: mocap files and folders into a clip library, headless.

Runs Blender in this process (the bpy module): registers the add-on from the source tree, starts
from an empty scene, runs the `courtside.import_clips` operator, prints the library table (or one
JSON object) and, with --blend, saves the .blend.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from ..blender_session import ensure_registered, quiet, report_text, save_blend

NAME = "import"
HELP = "Import BVH / FBX files or folders into a clip library and print its summary."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("paths", nargs="+", type=Path, metavar="PATH",
                        help="mocap files (.bvh, .fbx) or folders holding them (searched one level deep)")
    parser.add_argument("--blend", type=Path, metavar="OUT.blend", help="save the scene with the library here")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    parser.add_argument("--keep-tpose", action="store_true", help="keep the calibration (T-pose) frames")
    parser.add_argument("--no-sidecars", action="store_true", help="do not create sidecar files")
    parser.add_argument("--skip-bad-files", action="store_true",
                        help="import the good files and warn about the others (default: import nothing)")


def run(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    missing = [p for p in args.paths if not p.exists()]
    if missing:
        return _fail(f"{missing[0]}: no such file or folder")
    with quiet():
        import bpy

        ensure_registered()
        bpy.ops.wm.read_factory_settings(use_empty=True)
    from addon.blender.ops import import_ops
    from addon.core.library import BLENDER_MOCAP_EXTENSIONS, find_mocap

    files = find_mocap(args.paths, BLENDER_MOCAP_EXTENSIONS)
    if not files:
        return _fail(f"no .bvh or .fbx files in {', '.join(map(str, args.paths))}")

    try:
        with quiet():
            bpy.ops.courtside.import_clips(files=[{"name": str(p.resolve())} for p in files], directory="",
                                           remove_tpose=not args.keep_tpose, write_sidecars=not args.no_sidecars,
                                           skip_bad_files=args.skip_bad_files)
    except RuntimeError as error:  # the operator's ERROR report: names the file, the line and the problem
        return _fail(report_text(error))
    job = import_ops.last_job
    summaries = job.summaries  # from the core clips: exact (library entries hold float32 copies)
    if args.blend:
        try:
            save_blend(args.blend)
        except (OSError, RuntimeError) as error:
            return _fail(f"{args.blend}: cannot save ({report_text(error)})")
    seconds = time.perf_counter() - started
    _print_result(args, summaries, job.warnings, seconds)
    return 0


def _print_result(args, summaries, warnings, seconds: float) -> None:
    if args.json:
        print(json.dumps({"clips": [s.to_json() for s in summaries], "warnings": warnings,
                          "seconds": round(seconds, 3), "blend": str(args.blend) if args.blend else None}))
        return
    from addon.core.library import format_table

    for warning in warnings:
        print(f"courtside import: warning: {warning}", file=sys.stderr)
    print(format_table(summaries))
    if args.blend:
        print(f"saved {args.blend}")
    print(f"imported in {seconds:.2f} s")


def _fail(message: str) -> int:
    print(f"courtside import: {message}", file=sys.stderr)
    return 1
