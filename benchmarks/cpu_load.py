"""A competing CPU load that a benchmark starts itself: busy-loop processes, bounded in time.

    with cpu_load(2):        # two processes spinning in pure Python for the block
        ...                  # timed work; they are stopped (terminated, then killed) on exit

Each process also stops by itself after `seconds` (default 15 minutes), so a benchmark that dies
never leaves a spinning process behind. `conditions(load)` lists the benchmarks' two columns;
`machine_load()` is the 1-minute load average to print beside the numbers (other jobs on a
shared machine are part of "idle").
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from contextlib import contextmanager

_LOOP = "import time\nend = time.monotonic() + {seconds}\nwhile time.monotonic() < end:\n    pass\n"


@contextmanager
def cpu_load(processes: int = 2, seconds: float = 900.0, ramp_s: float = 0.5):
    """`processes` busy loops for the block (each ends by itself after `seconds`)."""
    procs = [subprocess.Popen([sys.executable, "-c", _LOOP.format(seconds=float(seconds))],
                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for _ in range(max(int(processes), 0))]
    try:
        time.sleep(ramp_s if procs else 0.0)  # let them start spinning before anything is timed
        yield procs
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def conditions(load: int) -> list[tuple[str, int]]:
    """The benchmarks' two columns: ("idle", 0) and ("load", `load`) busy processes (idle only for 0)."""
    return [("idle", 0)] + ([("load", int(load))] if load > 0 else [])


def machine_load() -> str:
    try:
        return f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs"
    except OSError:
        return f"{os.cpu_count()} CPUs"
