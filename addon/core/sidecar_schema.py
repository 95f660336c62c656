"""What a sidecar may hold, checked field by field when it is read and before it is written.

A sidecar is the user's file: a value of the wrong type or an absurd number (`"unit_scale": NaN`,
`"ball": "x"`, settings as a list) is refused with the field's name, never turned into a scene of
NaN keys or silently replaced by defaults. Unknown fields are kept (a later Courtside may add
some), but every number anywhere must be finite, so what is read can always be written back as
valid JSON.
"""
from __future__ import annotations

import json
import math

from .clip import UNIT_SCALE_RANGE
from .contacts import CONTACT_BONES, ContactSettings
from .errors import CourtsideError
from .labels import LABELS

BALL_SOURCES = ("auto", "none", "joint", "file", "object")
FPS_RANGE = (1.0, 1e4)  # the BVH reader's frame-time bounds
MAX_FRAME = 10 ** 9
MAX_TEXT = 4096  # characters in a name, a path or a note


class _Invalid(Exception):
    def __init__(self, field: str, problem: str):
        self.field, self.problem = field, problem


def _show(value) -> str:
    if isinstance(value, float) and not math.isfinite(value):
        return "NaN" if math.isnan(value) else ("Infinity" if value > 0 else "-Infinity")
    text = json.dumps(value, allow_nan=True, default=repr) if not isinstance(value, (dict, list)) else (
        "an object" if isinstance(value, dict) else "a list")
    return text if len(text) <= 60 else text[:57] + "..."


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _number(value, field, lo=None, hi=None):
    if not _is_number(value) or not math.isfinite(value) or (lo is not None and value < lo) or (
            hi is not None and value > hi):
        bounds = f" in [{lo:g}, {hi:g}]" if lo is not None and hi is not None else (
            f" >= {lo:g}" if lo is not None else "")
        raise _Invalid(field, f"must be a finite number{bounds}, got {_show(value)}")
    return value


def _whole(value, field, lo=0, hi=MAX_FRAME):
    if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
        raise _Invalid(field, f"must be a whole number in [{lo}, {hi}], got {_show(value)}")
    return value


def _text(value, field, choices=None):
    if not isinstance(value, str) or len(value) > MAX_TEXT or "\0" in value:
        raise _Invalid(field, f"must be a text of at most {MAX_TEXT} characters, got {_show(value)}")
    if choices is not None and value not in choices:
        raise _Invalid(field, f"must be one of {', '.join(choices)}, got {_show(value)}")
    return value


def _object(value, field) -> dict:
    if not isinstance(value, dict):
        raise _Invalid(field, f"must be an object {{...}}, got {_show(value)}")
    return value


def _list(value, field, length=None) -> list:
    if not isinstance(value, list) or (length is not None and len(value) != length):
        what = f"a list of {length}" if length is not None else "a list"
        raise _Invalid(field, f"must be {what}, got {_show(value)}")
    return value


def _bool(value, field):
    if not isinstance(value, bool):
        raise _Invalid(field, f"must be true or false, got {_show(value)}")
    return value


def _frame_range(value, field):
    start, end = _list(value, field, 2)
    _whole(start, f"{field}[0]")
    _whole(end, f"{field}[1]", lo=start)


def _source(value):
    for key in ("file", "sha1"):
        if key in _object(value, "source"):
            _text(value[key], f"source.{key}")


def _roles(value):
    for role, joint in _object(value, "roles").items():
        if isinstance(joint, list):
            for i, name in enumerate(joint):
                _text(name, f"roles.{role}[{i}]")
        else:
            _text(joint, f"roles.{role}")


def _ball(value):
    _object(value, "ball")
    if "source" in value:
        _text(value["source"], "ball.source", BALL_SOURCES)
    for key in ("joint", "file", "object"):
        if key in value:
            _text(value[key], f"ball.{key}")
    if "solved" in value:
        _bool(value["solved"], "ball.solved")
    for i, event in enumerate(_list(value.get("events", []), "ball.events")):
        frame, kind, hand = _list(event, f"ball.events[{i}]", 3)
        _whole(frame, f"ball.events[{i}][0]")
        _text(kind, f"ball.events[{i}][1]")
        _text(hand, f"ball.events[{i}][2]")
    for i, run in enumerate(_list(value.get("unsolved", []), "ball.unsolved")):
        _frame_range(run, f"ball.unsolved[{i}]")
    for i, note in enumerate(_list(value.get("notes", []), "ball.notes")):
        _text(note, f"ball.notes[{i}]")


def _contacts(value):
    _object(value, "contacts")
    if value.get("settings") is not None:
        settings = _object(value["settings"], "contacts.settings")
        for key in ContactSettings.__dataclass_fields__:
            if key in settings:
                _number(settings[key], f"contacts.settings.{key}", 0.0, 100.0)
    if "floor_plane" in value:
        for i, v in enumerate(_list(value["floor_plane"], "contacts.floor_plane", 3)):
            _number(v, f"contacts.floor_plane[{i}]", -1e6, 1e6)
    if "floor" in value:
        _number(value["floor"], "contacts.floor", -1e6, 1e6)
    if value.get("intervals") is not None:
        for bone, runs in _object(value["intervals"], "contacts.intervals").items():
            _text(bone, "contacts.intervals", CONTACT_BONES)
            for i, run in enumerate(_list(runs, f"contacts.intervals.{bone}")):
                _frame_range(run, f"contacts.intervals.{bone}[{i}]")
    for i, record in enumerate(_list(value.get("overrides", []), "contacts.overrides")):
        where = f"contacts.overrides[{i}]"
        _object(record, where)
        missing = [k for k in ("bone", "start", "end", "value") if k not in record]
        if missing:
            raise _Invalid(where, f"needs {', '.join(missing)}")
        _text(record["bone"], f"{where}.bone", CONTACT_BONES)
        _whole(record["start"], f"{where}.start")
        _whole(record["end"], f"{where}.end", lo=record["start"])
        if record["value"] not in (0, 1) or not isinstance(record["value"], (bool, int)):
            raise _Invalid(f"{where}.value", f"must be 0, 1, true or false, got {_show(record['value'])}")


def _labels(value):
    _object(value, "labels")
    if "edited" in value:
        _bool(value["edited"], "labels.edited")
    for i, seg in enumerate(_list(value.get("segments", []), "labels.segments")):
        where = f"labels.segments[{i}]"
        _object(seg, where)
        missing = [k for k in ("label", "start", "end") if k not in seg]
        if missing:
            raise _Invalid(where, f"needs {', '.join(missing)}")
        _text(seg["label"], f"{where}.label", LABELS)
        _whole(seg["start"], f"{where}.start")
        _whole(seg["end"], f"{where}.end", lo=seg["start"])


def _phases(value):
    _object(value, "phases")
    for i, bone in enumerate(_list(value.get("bones", []), "phases.bones")):
        _text(bone, f"phases.bones[{i}]")
    for key in ("mean_frequency_hz", "fit_rmse"):
        for i, v in enumerate(_list(value.get(key, []), f"phases.{key}")):
            if v is not None:  # null: not measured (a bone never in contact)
                _number(v, f"phases.{key}[{i}]", 0.0, 1e6)


_FIELDS = {
    "source": _source,
    "unit_scale": lambda v: v is None or _number(v, "unit_scale", *UNIT_SCALE_RANGE),
    "roles": _roles,
    "frames": lambda v: _whole(v, "frames", lo=1),
    "fps": lambda v: _number(v, "fps", *FPS_RANGE),
    "ball": _ball,
    "contacts": _contacts,
    "labels": _labels,
    "phases": _phases,
}


def _non_finite(data) -> str | None:
    """The field path of the first NaN / infinite number anywhere (iterative: any depth)."""
    stack = [("", data)]
    while stack:
        where, value = stack.pop()
        if isinstance(value, float) and not math.isfinite(value):
            return where or "(top level)"
        if isinstance(value, dict):
            stack.extend((f"{where}.{k}" if where else str(k), v) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((f"{where}[{i}]", v) for i, v in enumerate(value))
    return None


def validate_sidecar(data: dict, path) -> dict:
    """`data` when every field is well-formed, else a CourtsideError naming the file and the field."""
    try:
        if not isinstance(data, dict):
            raise _Invalid("(top level)", f"must be an object {{...}}, got {_show(data)}")
        for key, check in _FIELDS.items():
            if key in data and not (key in ("roles", "ball", "contacts", "labels", "phases") and data[key] is None):
                check(data[key])
        where = _non_finite(data)
        if where is not None:
            raise _Invalid(where, "must be a finite number, got NaN or Infinity")
    except _Invalid as bad:
        raise CourtsideError(f'field "{bad.field}": {bad.problem}', path) from None
    return data
