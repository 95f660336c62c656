"""Motion quality of the shipped default network (or `--model` bundles side by side): `courtside
evaluate` on every shipped control preset x style (and no style) x 3 seeds against the held-out
CMU clips, the summary printed, the report (report.md, plots, results.json) in --out.

    python benchmarks/bench_quality.py [--model A.npz --model B.npz] [--seeds 3] [--out DIR]

docs/evaluation.md records its numbers for the shipped default.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from courtside.cli import main as courtside  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", action="append", help="model bundle (repeat to compare; default: the shipped one)")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--seconds", type=float, help="at most this long per preset (default: its duration)")
    parser.add_argument("--out", type=Path, help="report folder (default: a temporary one, removed afterwards)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="courtside_quality_") as tmp:
        out = args.out or Path(tmp)
        argv = ["evaluate", "--out", str(out), "--seeds", str(args.seeds), "--quiet"]
        for model in args.model or []:
            argv += ["--model", model]
        if args.seconds:
            argv += ["--seconds", str(args.seconds)]
        started = time.perf_counter()
        code = courtside(argv)
        print(f"bench_quality: {time.perf_counter() - started:.0f} s" + ("" if args.out else " (report not kept; "
              "pass --out DIR to keep it)"))
        return code


if __name__ == "__main__":
    raise SystemExit(main())
