"""numpy's OpenBLAS thread count, set through OpenBLAS's own C API (ctypes; no extra dependency).

Why: the runtime's products are tiny (one character is a matrix-vector product per layer, 0.2 ms).
On an idle machine two BLAS threads share such a product; on a busy one (Blender's viewport and
depsgraph threads, a render, another job) a multi-threaded call waits for a worker that has no core,
and OpenBLAS's idle workers spin for ~0.1 s after each call, taking the core from the caller.
Measured on the shared 2-core machine under a competing load (benchmarks/bench_runtime.py,
docs/runtime.md): the live step in Blender, median 3.9 ms on one thread against 67 ms on two; the
demo 3.0x real time against 1.1x. So the runtime runs its work on `RUNTIME_THREADS` (1) threads,
set for the duration of a step or a synthesis and restored after it, so that numpy elsewhere in
the process keeps its own setting.

    with runtime():             # RUNTIME_THREADS for the controller's work
        controller.step(...)
    with limited(2): ...        # any count; restored on exit
    get_threads(), set_threads(n)

Where numpy's BLAS is not an OpenBLAS this module finds (MKL, Accelerate, a system BLAS with
other symbol names), every function does nothing and returns None.
"""
from __future__ import annotations

import ctypes
import glob
import os
import sys
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

import numpy as np

# The thread count the runtime uses (see the module docstring); None leaves numpy's setting alone.
# Benchmarks change it to compare; a user with many idle cores and many characters may too.
RUNTIME_THREADS: int | None = 1

# (getter, setter) names: OpenBLAS built with 64-bit integers (numpy's wheels: suffix 64_), plain,
# and the scipy-openblas builds numpy 2 ships (prefix scipy_).
_SYMBOLS = tuple((f"{p}openblas_get_num_threads{s}", f"{p}openblas_set_num_threads{s}")
                 for p in ("", "scipy_") for s in ("64_", "", "_64"))


class _Api:
    def __init__(self, path: str, get, put):
        self.path, self._get, self._put = path, get, put
        self._get.restype, self._get.argtypes = ctypes.c_int, []
        self._put.restype, self._put.argtypes = None, [ctypes.c_int]

    def get(self) -> int:
        return int(self._get())

    def set(self, count: int) -> None:
        self._put(int(count))


def _loaded_libraries() -> list[str]:
    """Shared objects mapped into this process whose name says openblas (Linux; [] elsewhere)."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as maps:
            paths = {line.split(None, 5)[-1].strip() for line in maps if "openblas" in line.lower()}
    except OSError:
        return []
    return sorted(p for p in paths if p.startswith("/"))


def _candidates() -> list[str]:
    """numpy's own OpenBLAS: the copy its wheel bundles (numpy.libs beside the package on Linux and
    Windows, numpy/.libs in older Windows wheels, numpy/.dylibs on macOS), loaded ones first; then an
    OpenBLAS already loaded from elsewhere (a distribution's numpy links the system's), never
    scipy's own copy (a separate library with its own threads)."""
    folder = Path(np.__file__).resolve().parent
    bundled = []
    for where in (folder.parent / "numpy.libs", folder / ".libs", folder / ".dylibs"):
        bundled += sorted(glob.glob(str(where / "*openblas*")))
    loaded = _loaded_libraries()
    first = [p for p in bundled if p in loaded] + [p for p in bundled if p not in loaded]
    return first + [p for p in loaded if p not in first and "scipy" not in p.lower()]


@lru_cache(maxsize=1)
def _api() -> _Api | None:
    mode = ctypes.DEFAULT_MODE
    if sys.platform != "win32" and hasattr(os, "RTLD_NOLOAD"):
        mode = os.RTLD_NOLOAD | os.RTLD_LAZY  # only a library numpy has loaded already
    np.dot(np.ones((2, 2)), np.ones((2, 2)))  # make sure the BLAS is initialised
    for path in _candidates():
        try:
            lib = ctypes.CDLL(path, mode=mode)
        except OSError:
            continue
        for get_name, set_name in _SYMBOLS:
            get, put = getattr(lib, get_name, None), getattr(lib, set_name, None)
            if get is not None and put is not None:
                return _Api(path, get, put)
    return None


def library() -> str | None:
    """The path of the OpenBLAS this module controls, or None when none is found."""
    api = _api()
    return api.path if api else None


def get_threads() -> int | None:
    """numpy's OpenBLAS thread count now, or None when it cannot be read."""
    api = _api()
    return api.get() if api else None


def set_threads(count: int | None) -> int | None:
    """Set the thread count (count >= 1; None changes nothing); returns the previous count (None
    when no OpenBLAS is found)."""
    api = _api()
    if api is None:
        return None
    previous = api.get()
    if count is not None:
        if int(count) < 1:
            raise ValueError(f"BLAS thread count must be at least 1, got {count}")
        if int(count) != previous:
            api.set(int(count))
    return previous


@contextmanager
def limited(count: int | None):
    """numpy's OpenBLAS on `count` threads inside the block, the previous count restored after it
    (also when the block raises). Yields the count in force (None: unknown)."""
    previous = set_threads(count)
    try:
        yield get_threads() if previous is not None else None
    finally:
        if previous is not None and count is not None and count != previous:
            set_threads(previous)


def runtime():
    """`limited(RUNTIME_THREADS)`, read when called: what the controller's callers wrap its work in."""
    return limited(RUNTIME_THREADS)


__all__ = ["RUNTIME_THREADS", "get_threads", "library", "limited", "runtime", "set_threads"]
