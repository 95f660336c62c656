"""Big BVH files: time and peak memory of `inspect` (read + convert + prepare) and `analyze`.

Generates its own file: the MOTION lines of a CMU clip (../shared/data/cmu) tiled into a temporary
folder until the file reaches --inspect-mb (default 200 MB, ~277,000 frames of 31 joints), and a
smaller one for the analysis (--analyze-mb, default 50 MB). Each measurement runs in a fresh
subprocess; its peak memory is the process's maximum resident set (ru_maxrss), with the idle
interpreter + numpy import measured the same way as the floor. The baseline in the same run is the
motion's own float32 size (frames x channels x 4 bytes), the size the issue asks memory to stay a
small multiple of.

    python benchmarks/bench_big_files.py [--inspect-mb 200] [--analyze-mb 50] [--clip 06_13]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CMU = REPO.parent / "shared" / "data" / "cmu"

CHILD = r"""
import json, resource, sys, time
sys.path.insert(0, {repo!r})
import numpy as np
from addon.core.library import load_clip, summarize
from addon.core.analysis import analyze_clip
mode, path = sys.argv[1], sys.argv[2]
start = time.perf_counter()
if mode == "inspect":
    summary = summarize(load_clip(path), path)
    frames = summary.frames
elif mode == "analyze":
    stages = []
    analysis = analyze_clip(load_clip(path), progress=lambda s: stages.append((s, time.perf_counter() - start)))
    frames = analysis.clip.frames
    print(json.dumps({{"stages": stages}}), file=sys.stderr)
else:
    frames = 0
seconds = time.perf_counter() - start
print(json.dumps({{"seconds": seconds, "frames": frames,
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}}))
"""


def make_big_bvh(source: Path, target: Path, megabytes: float) -> tuple[int, int]:
    """Tile the source's motion lines to about `megabytes`; returns (frames, channels)."""
    lines = source.read_text().splitlines()
    ft = next(i for i, line in enumerate(lines) if line.startswith("Frame Time"))
    head, motion = lines[:ft - 1], lines[ft + 2:]  # motion without the T-pose frame
    row_bytes = sum(len(m) + 1 for m in motion) / len(motion)
    frames = int(megabytes * 1e6 / row_bytes)
    with open(target, "w") as f:
        f.write("\n".join(head) + f"\nFrames: {frames}\n{lines[ft]}\n")
        full, rest = divmod(frames, len(motion))
        block = "\n".join(motion) + "\n"
        for _ in range(full):
            f.write(block)
        f.write("".join(m + "\n" for m in motion[:rest]))
    return frames, len(motion[0].split())


def measure(mode: str, path: Path) -> dict:
    run = subprocess.run([sys.executable, "-c", CHILD.format(repo=str(REPO)), mode, str(path)],
                         capture_output=True, text=True)
    if run.returncode:
        raise SystemExit(f"{mode} failed:\n{run.stderr}")
    out = json.loads(run.stdout.strip().splitlines()[-1])
    if run.stderr.strip().startswith("{"):
        out.update(json.loads(run.stderr.strip().splitlines()[-1]))
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--inspect-mb", type=float, default=200)
    parser.add_argument("--analyze-mb", type=float, default=50)
    parser.add_argument("--clip", default="06_13")
    args = parser.parse_args()
    source = CMU / f"{args.clip}.bvh"
    floor = measure("none", source)["peak_mb"]
    print(f"interpreter + numpy + imports alone: {floor:.0f} MB resident")
    with tempfile.TemporaryDirectory() as tmp:
        for mode, mb in (("inspect", args.inspect_mb), ("analyze", args.analyze_mb)):
            path = Path(tmp) / f"big_{mode}.bvh"
            frames, channels = make_big_bvh(source, path, mb)
            size_mb = path.stat().st_size / 1e6
            motion_mb = frames * channels * 4 / 2 ** 20
            result = measure(mode, path)
            extra = result["peak_mb"] - floor
            print(f"{mode:8s} {size_mb:6.0f} MB file, {frames:,} frames x {channels} channels: "
                  f"{result['seconds']:6.1f} s, peak {result['peak_mb']:6.0f} MB resident "
                  f"({extra:.0f} MB above the floor) = {extra / motion_mb:.1f}x the motion's float32 size "
                  f"({motion_mb:.0f} MB)")
            for stage, at in result.get("stages", []):
                print(f"           stage {stage:12s} started at {at:6.1f} s")
            path.unlink()


if __name__ == "__main__":
    main()
