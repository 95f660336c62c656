"""Atomic file writes: a crash at any moment leaves the old file or the new one, never half a file.

Used for sidecars, datasets, checkpoints, bundles and run metadata.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import BinaryIO, Callable

from .errors import CourtsideError


def write_atomic(path, write: Callable[[BinaryIO], None]) -> None:
    """Call `write(file)` on a temporary file in the target's folder, fsync, then rename it over `path`.

    A crash or an error at any moment leaves the previous file untouched and no temporary file
    behind. An OSError (full disk, read-only folder) becomes a CourtsideError naming the file.
    """
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise CourtsideError(f"cannot write here ({exc.strerror or exc})", path) from None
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
            raise CourtsideError(f"cannot write the file ({exc.strerror or exc}); "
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
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.tmp", suffix=path.suffix, dir=path.parent)
        os.close(fd)
    except OSError as exc:
        raise CourtsideError(f"cannot write here ({exc.strerror or exc})", path) from None
    tmp = Path(tmp)
    try:
        write(tmp)
        if not tmp.is_file() or tmp.stat().st_size == 0:
            raise CourtsideError("nothing was written", path)
        os.chmod(tmp, _file_mode(path))
        os.replace(tmp, path)
    except OSError as exc:
        raise CourtsideError(f"cannot write the file ({exc.strerror or exc}); "
                             "any previous version of it is left intact", path) from None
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



def write_text_atomic(path, text: str) -> None:
    write_atomic(path, lambda f: f.write(text.encode("utf-8")))
