"""File names made from data: a preset's, take's, clip's or style's name becomes one safe path component.

Names come from JSON files anyone can hand a user ("name": "../../escaped", "/etc/x", "CON",
"a\\b", "\\u0000"); joined to a folder unchecked they write outside it. `safe_component` reduces any
string to a single file name that is valid on Linux, macOS and Windows; `file_in` joins it to a
folder and checks (belt and braces) that the result still lies in that folder.
"""
from __future__ import annotations

import re
import unicodedata
from pathlib import Path

from .errors import CourtsideError

MAX_BYTES = 100  # UTF-8 bytes: room for suffixes ("_seed12.usda") and temporary-file prefixes under 255

# Characters Windows refuses in a file name, both separators, and every control character.
_FORBIDDEN = re.compile(r'[<>:"/\\|?*\x00-\x1f\x7f]')
# Device names Windows reserves whatever the extension ("con.txt" is the console too).
_RESERVED = {"CON", "PRN", "AUX", "NUL", "CONIN$", "CONOUT$",
             *(f"COM{c}" for c in "0123456789¹²³"), *(f"LPT{c}" for c in "0123456789¹²³")}


def safe_component(name, fallback: str = "untitled", max_bytes: int = MAX_BYTES) -> str:
    """`name` as one file name: no separators of either kind, no `..`, no control or format
    characters, no leading dots (no hidden files), no dots, spaces or underscores at either end, no Windows-reserved
    names or characters, at most `max_bytes` UTF-8 bytes; `fallback` when nothing is left.
    Ordinary names ("dribble_forward", "Ñandú 2") come back unchanged."""
    return _reduce(name, max_bytes) or _reduce(fallback, max_bytes) or "untitled"


def _reduce(name, max_bytes: int) -> str:
    text = unicodedata.normalize("NFC", "" if name is None else str(name))
    # Cc control, Cf format (bidi overrides that disguise an extension), Cs lone surrogates, line separators
    text = "".join("_" if unicodedata.category(c) in ("Cc", "Cf", "Cs", "Zl", "Zp") else c for c in text)
    text = _FORBIDDEN.sub("_", text)
    text = re.sub(r"\.{2,}", ".", text)
    text = re.sub(r"_{2,}", "_", text)
    text = text.strip(" ._")  # "../../x" -> "x"; "..." -> ""
    text = _truncate_utf8(text, max_bytes).rstrip(" .")
    if text and text.split(".", 1)[0].rstrip(" ").upper() in _RESERVED:
        text = _truncate_utf8("_" + text, max_bytes).rstrip(" .")
    return text


def _truncate_utf8(text: str, max_bytes: int) -> str:
    encoded = text.encode("utf-8", "surrogatepass")
    if len(encoded) <= max_bytes:
        return text
    return encoded[:max_bytes].decode("utf-8", "ignore")  # never half a character


def check_inside(folder, path) -> Path:
    """`path` if its folder is `folder` or lies inside it (symbolic links resolved, the file itself
    not followed: a rename replaces a link, never its target); otherwise a CourtsideError."""
    folder, path = Path(folder), Path(path)
    where = path.parent.resolve() / path.name
    base = folder.resolve()
    if path.name in ("", ".", "..") or not where.parent.is_relative_to(base):
        raise CourtsideError(f"the file name would leave the folder {folder}; not written", path)
    return path


def file_in(folder, name, suffix: str = "", fallback: str = "untitled") -> Path:
    """`folder / (safe_component(name) + suffix)`, checked to stay inside `folder`."""
    folder = Path(folder)
    return check_inside(folder, folder / (safe_component(name, fallback) + suffix))


__all__ = ["safe_component", "check_inside", "file_in", "MAX_BYTES"]
