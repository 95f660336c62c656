"""Per-clip sidecar files (`<name>.courtside.json` next to the mocap), versioned, written atomically.

The sidecar keeps what a user decided about a clip (roles, ball source, and later contacts and
labels) outside the .blend, so it survives re-import and can be versioned with the mocap.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from .atomic import write_text_atomic
from .errors import CourtsideError
from .sidecar_schema import validate_sidecar

FORMAT = "courtside-sidecar"
VERSION = 1
SUFFIX = ".courtside.json"


def sidecar_path(mocap_path, folder=None) -> Path:
    """Where the sidecar of `mocap_path` lives: next to it, or in `folder` when given."""
    mocap = Path(mocap_path)
    return (Path(folder) if folder else mocap.parent) / (mocap.stem + SUFFIX)


def file_digest(path) -> str:
    h = hashlib.sha1()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def new_sidecar(mocap_path) -> dict:
    return {"format": FORMAT, "version": VERSION,
            "source": {"file": Path(mocap_path).name, "sha1": file_digest(mocap_path)}}


MAX_SIDECAR_BYTES = 256 << 20  # labels and contacts of hours of motion take a few MB


def read_sidecar(path) -> dict | None:
    """The sidecar's content, or None when there is none. A damaged or invalid one is an error
    naming the file (and the field), never ignored or replaced; the file is left as it is."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_SIDECAR_BYTES:
            raise CourtsideError(f"sidecar is over {MAX_SIDECAR_BYTES >> 20} MB; not a Courtside sidecar?", path)
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        raise CourtsideError(f"cannot read sidecar ({exc})", path) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CourtsideError(f"sidecar is not valid JSON ({exc.msg})", path, exc.lineno) from None
    except RecursionError:
        raise CourtsideError("sidecar is not a Courtside sidecar (JSON nested too deeply)", path) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CourtsideError(f"not a Courtside sidecar (no \"format\": \"{FORMAT}\")", path)
    version = data.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise CourtsideError("sidecar has no valid version", path)
    if version > VERSION:
        raise CourtsideError(f"sidecar version {version} is newer than this Courtside ({VERSION}); update", path)
    return validate_sidecar(data, path)


def write_sidecar(path, data: dict) -> None:
    # Every writer goes through here: a folder without write bits is read-only data (even for root).
    folder = Path(path).parent
    if folder.is_dir() and not folder_is_writable(folder):
        raise CourtsideError(f"cannot write the sidecar: {folder} is a read-only folder (choose a sidecar "
                             "folder)", path)
    data = validate_sidecar({**data, "format": FORMAT, "version": VERSION}, path)
    try:  # never NaN / Infinity (not JSON); validation names the field first, this is the last guard
        text = json.dumps(data, indent=2, sort_keys=False, allow_nan=False)
    except (ValueError, TypeError, RecursionError) as exc:
        raise CourtsideError(f"sidecar content cannot be written as JSON ({exc})", path) from None
    write_text_atomic(path, text + "\n")


def folder_is_writable(folder) -> bool:
    """Writable for this user and not marked read-only for everyone.

    Root may write anywhere, but a folder without write bits (shared, read-only data such as the
    CMU set) is treated as read-only by intent: Courtside never drops files into it.
    """
    folder = Path(folder)
    try:
        return os.access(folder, os.W_OK) and bool(folder.stat().st_mode & 0o222)
    except OSError:
        return False
