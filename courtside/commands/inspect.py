"""`courtside inspect PATH... [--json]`: what Courtside sees in mocap files, without Blender."""
from __future__ import annotations

import json
import sys

from addon.core.errors import CourtsideError
from addon.core.library import find_mocap, load_clip, summarize

NAME = "inspect"
HELP = "Parse mocap files and print frames, fps, units, T-pose, bone roles and mirror pairs"


def add_arguments(parser):
    parser.add_argument("paths", nargs="+", metavar="PATH", help="BVH or joint-position (npz, CSV, JSON) files, or folders of them")
    parser.add_argument("--json", action="store_true", help="print one JSON list, an object per file")
    parser.add_argument("--keep-tpose", action="store_true", help="do not detect and remove a T-pose frame")


def _describe(summary) -> str:
    roles = summary.roles
    limbs = ", ".join(f"{k}={v}" for k, v in roles.items() if isinstance(v, str))
    lines = [
        f"{summary.path}",
        f"  frames {summary.frames} at {summary.fps:g} fps ({summary.duration:.2f} s), {summary.joints} joints",
        f"  unit scale {summary.unit_scale:.6g} ({summary.unit_name} -> m), standing height {summary.height_m:.3f} m",
        f"  T-pose frame {summary.tpose_frame if summary.tpose_frame is not None else 'none'}, ball {summary.ball_source}",
        f"  roles: {limbs}",
        f"  spine: {' > '.join(roles.get('spine', [])) or '-'}",
        f"  posture bones ({len(roles.get('posture', []))}): {', '.join(roles.get('posture', []))}",
        f"  mirror pairs ({len(summary.mirror_pairs)}): " + ", ".join(f"{a}<->{b}" for a, b in summary.mirror_pairs),
    ]
    return "\n".join(lines)


def run(args) -> int:
    paths = find_mocap(args.paths)
    if not paths:
        print("courtside inspect: no mocap files found in " + ", ".join(args.paths), file=sys.stderr)
        return 1
    results, failed = [], 0
    for path in paths:
        try:
            summary = summarize(load_clip(path, remove_tpose=not args.keep_tpose, use_sidecar=True), path)
            results.append(summary.to_json())
            if not args.json:
                print(_describe(summary))
        except CourtsideError as exc:
            failed += 1
            results.append({"path": str(path), "error": exc.problem if exc.path else str(exc),
                            **({"line": exc.line} if exc.line is not None else {})})
            if not args.json:
                print(f"error: {exc}", file=sys.stderr)
    if args.json:
        print(json.dumps(results, indent=2))
    return 1 if failed else 0
