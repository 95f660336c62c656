"""Atomic file writes: a crash at any moment leaves the old file or the new one, never half a file.

Used for sidecars, datasets, checkpoints, bundles, exports and run metadata. The temporary file
lies beside the target and carries the writer's process id (`.NAME.<pid>-XXXXXXXX.tmp`,
`.STEM.tmp<pid>-XXXXXXXX.EXT`), so the next write to the same target can remove what a killed
writer left without ever touching the file of a writer that is still running.
"""
from __future__ import annotations

import errno
import os
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import BinaryIO, Callable

from .errors import CourtsideError

# A temporary file of the naming before process ids (no pid to ask) counts as orphaned this long
# after its last change: no writer of ours holds one that long without writing to it.
STALE_SECONDS = 60.0
NO_SPACE = "No space left on device"  # one wording for a full disk, whatever wrote the file
_NAME_BYTES = 120  # of the target's name inside a temporary name (file names stop at 255 bytes)
_WITH_PID = re.compile(r"(\d+)-[a-z0-9_]{8}")  # tempfile's random part: 8 of [a-z0-9_]
_WITHOUT_PID = re.compile(r"[a-z0-9_]{8}")
_PXR_TEMP = re.compile(r"(\d+-[a-z0-9_]{8})\.[A-Za-z0-9]{6}")  # pxr's ArchMakeTmpFile: 6 random characters


def write_atomic(path, write: Callable[[BinaryIO], None]) -> None:
    """Call `write(file)` on a temporary file in the target's folder, fsync, then rename it over `path`.

    A crash or an error at any moment leaves the previous file untouched and no temporary file
    behind. An OSError (full disk, read-only folder) becomes a CourtsideError naming the file.
    """
    path = Path(path)
    prefix, suffix = _temporary_name(path, False)
    remove_stale_temporaries(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f"{prefix}{os.getpid()}-", suffix=suffix, dir=path.parent)
    except OSError as exc:
        raise CourtsideError(f"cannot write here ({_problem(exc)})", path) from None
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _file_mode(path))
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise CourtsideError(f"cannot write the file ({_problem(exc)}); "
                                 "any previous version of it is left intact", path) from exc
        raise
    try:  # make the rename itself durable
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError:
        pass


def write_atomic_path(path, write: Callable[[Path], None]) -> None:
    """`write_atomic` for writers that take a file name rather than a file object (USD layers,
    Blender's image and .blend savers): `write(tmp)` writes a temporary file in the target's folder
    whose name keeps the target's extension (those writers pick the format by it), which is then
    renamed over `path`. On any error the temporary file is removed and the old file left intact."""
    path = Path(path)
    prefix, suffix = _temporary_name(path, True)
    remove_stale_temporaries(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f"{prefix}{os.getpid()}-", suffix=suffix, dir=path.parent)
        os.close(fd)
    except OSError as exc:
        raise CourtsideError(f"cannot write here ({_problem(exc)})", path) from None
    tmp = Path(tmp)
    try:
        write(tmp)
        if not tmp.is_file() or tmp.stat().st_size == 0:
            raise CourtsideError("nothing was written", path)
        os.chmod(tmp, _file_mode(path))
        os.replace(tmp, path)
    except OSError as exc:
        raise CourtsideError(f"cannot write the file ({_problem(exc)}); "
                             "any previous version of it is left intact", path) from exc
    finally:
        for leftover in (tmp, Path(f"{tmp}1")):  # Blender keeps a backup "<file>1" of a file it overwrites
            try:
                leftover.unlink()
            except OSError:
                pass


def _file_mode(path: Path) -> int:
    try:
        return path.stat().st_mode & 0o777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def _problem(exc: OSError) -> str:
    """The reason in a user's words; a full disk and an exhausted quota read alike."""
    if exc.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC)):
        return NO_SPACE
    return exc.strerror or str(exc)


# -- orphaned temporary files ------------------------------------------------------------------------

def _temporary_name(path: Path, keep_extension: bool) -> tuple[str, str]:
    """(prefix before `<pid>-XXXXXXXX`, suffix) of the temporary files for `path`."""
    if keep_extension:
        return f".{_clip_bytes(path.stem)}.tmp", path.suffix
    return f".{_clip_bytes(path.name)}.", ".tmp"


def _clip_bytes(text: str) -> str:
    return text.encode("utf-8", "surrogateescape")[:_NAME_BYTES].decode("utf-8", "ignore")


def remove_stale_temporaries(path) -> list[Path]:
    """Remove the temporary files that writers of `path` were killed holding; returns them.

    A file is stale when the process named in it is gone, or (older naming, no process id) when it
    has not changed for `STALE_SECONDS`. The temporary file of a live writer, in this process or
    another, is never touched. Failures are ignored: cleaning up must never stop a write.
    """
    path = Path(path)
    removed = []
    now = time.time()
    try:
        entries = list(os.scandir(path.parent))
    except OSError:
        return removed
    for keep_extension in (False, True):
        prefix, suffix = _temporary_name(path, keep_extension)
        # Blender keeps a backup "<file>1" of a file it overwrites, so the kept-extension writer's has one too
        suffixes = (suffix, f"{suffix}1") if keep_extension else (suffix,)
        for entry in entries:
            name = entry.name
            middles = [name[len(prefix):len(name) - len(s)] for s in suffixes
                       if name.startswith(prefix) and name.endswith(s) and len(name) > len(prefix) + len(s)]
            if keep_extension and name.startswith(prefix):
                # USD saves our temporary layer through a temporary file of its own,
                # "<our temporary name without extension>.XXXXXX", left behind when killed too.
                pxr_temp = _PXR_TEMP.fullmatch(name[len(prefix):])
                if pxr_temp:
                    middles.append(pxr_temp.group(1))
            middle = next((m for m in middles if _WITH_PID.fullmatch(m) or _WITHOUT_PID.fullmatch(m)), None)
            if middle is None:
                continue
            with_pid = _WITH_PID.fullmatch(middle)
            try:
                if with_pid:
                    if _process_alive(int(with_pid.group(1))):
                        continue
                elif now - entry.stat().st_mtime < STALE_SECONDS:
                    continue
                if entry.is_file(follow_symlinks=False):
                    os.unlink(entry.path)
                    removed.append(Path(entry.path))
            except OSError:
                pass
    return removed


def _process_alive(pid: int) -> bool:
    """Whether process `pid` is running on this machine (a zombie is not); unsure means alive."""
    if pid == os.getpid():
        return True
    if pid <= 0:
        return False
    if sys.platform == "win32":  # os.kill(pid, 0) would terminate the process on Windows
        return _windows_process_alive(pid)
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, OverflowError):  # no such process (or no such pid at all)
        return False
    except OSError:  # EPERM: alive, another user's
        return True
    try:  # Linux: a killed child its parent has not reaped yet is a zombie, already gone for us
        with open(f"/proc/{pid}/stat", "rb") as f:
            return f.read().rsplit(b")", 1)[1].split()[0] != b"Z"
    except (OSError, IndexError):
        return True


def _windows_process_alive(pid: int) -> bool:
    import ctypes

    kernel32 = ctypes.WinDLL("kernel32", use_last_error=True)
    handle = kernel32.OpenProcess(0x1000, False, pid)  # PROCESS_QUERY_LIMITED_INFORMATION
    if not handle:
        return ctypes.get_last_error() == 5  # access denied: it exists
    try:
        code = ctypes.c_ulong()
        if not kernel32.GetExitCodeProcess(handle, ctypes.byref(code)):
            return True
        return code.value == 259  # STILL_ACTIVE
    finally:
        kernel32.CloseHandle(handle)


def write_text_atomic(path, text: str) -> None:
    write_atomic(path, lambda f: f.write(text.encode("utf-8")))
