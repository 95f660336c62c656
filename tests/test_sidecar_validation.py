"""Hostile sidecars: every field checked on reading, named in the error, the file left as it was;
writing never emits NaN / Infinity; the command line refuses them without touching the file."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from addon.core.contacts import ContactSettings
from addon.core.errors import CourtsideError
from addon.core.library import load_clip
from addon.core.sidecar import new_sidecar, read_sidecar, write_sidecar

REPO = Path(__file__).resolve().parents[1]
HEAD = '{"format": "courtside-sidecar", "version": 1, '

# (field text spliced into a sidecar, the field the error must name, a word of the problem)
BAD_FIELDS = {
    "unit_scale NaN": ('"unit_scale": NaN', "unit_scale", "got NaN"),
    "unit_scale huge": ('"unit_scale": 1e308', "unit_scale", "[0.0001, 10000]"),
    "unit_scale zero": ('"unit_scale": 0', "unit_scale", "finite number"),
    "unit_scale negative": ('"unit_scale": -1', "unit_scale", "finite number"),
    "unit_scale infinity": ('"unit_scale": 1e999', "unit_scale", "Infinity"),
    "unit_scale text": ('"unit_scale": "2"', "unit_scale", "finite number"),
    "unit_scale bool": ('"unit_scale": true', "unit_scale", "finite number"),
    "ball text": ('"ball": "x"', "ball", "must be an object"),
    "ball source": ('"ball": {"source": "moon"}', "ball.source", "one of auto"),
    "ball joint": ('"ball": {"source": "joint", "joint": 3}', "ball.joint", "text"),
    "labels text": ('"labels": "x"', "labels", "must be an object"),
    "segments dict": ('"labels": {"segments": {}}', "labels.segments", "must be a list"),
    "segment label": ('"labels": {"segments": [{"label": "fly", "start": 0, "end": 1}]}', "labels.segments[0].label",
                      "one of stand"),
    "segment end": ('"labels": {"segments": [{"label": "move", "start": 5, "end": 1}]}', "labels.segments[0].end",
                    "whole number"),
    "edited": ('"labels": {"edited": "yes"}', "labels.edited", "true or false"),
    "settings list": ('"contacts": {"settings": [1, 2]}', "contacts.settings", "must be an object"),
    "settings NaN": ('"contacts": {"settings": {"foot_height": NaN}}', "contacts.settings.foot_height", "NaN"),
    "intervals": ('"contacts": {"intervals": {"left_foot": [[3]]}}', "contacts.intervals.left_foot[0]", "list of 2"),
    "override bone": ('"contacts": {"overrides": [{"bone": "nose", "start": 0, "end": 1, "value": 1}]}',
                      "contacts.overrides[0].bone", "one of left_foot"),
    "override missing": ('"contacts": {"overrides": [{"bone": "ball"}]}', "contacts.overrides[0]", "needs start"),
    "roles": ('"roles": {"left_hand": 7}', "roles.left_hand", "text"),
    "frames": ('"frames": 1.5', "frames", "whole number"),
    "fps": ('"fps": 0', "fps", "finite number"),
    "phases NaN": ('"phases": {"fit_rmse": [NaN]}', "phases.fit_rmse[0]", "NaN"),
    "unknown NaN": ('"later": {"x": [1, Infinity]}', "later.x[1]", "NaN or Infinity"),
}


@pytest.mark.parametrize("case", sorted(BAD_FIELDS))
def test_bad_field_is_named_and_the_file_kept(tmp_path, case):
    field_text, field, problem = BAD_FIELDS[case]
    path = tmp_path / "06_02.courtside.json"
    path.write_text(HEAD + field_text + "}")
    before = path.read_bytes()
    with pytest.raises(CourtsideError) as info:
        read_sidecar(path)
    message = str(info.value)
    assert message.startswith(f'{path}: field "{field}": '), message
    assert problem in message
    assert path.read_bytes() == before


def test_deep_nesting_is_a_named_error(tmp_path):
    path = tmp_path / "deep.courtside.json"
    path.write_text(HEAD + '"x": ' + "[" * 200_000 + "]" * 200_000 + "}")
    with pytest.raises(CourtsideError, match="nested too deeply") as info:
        read_sidecar(path)
    assert str(path) in str(info.value)


def test_top_level_list_and_bool_version(tmp_path):
    path = tmp_path / "x.courtside.json"
    path.write_text("[1, 2]")
    with pytest.raises(CourtsideError, match="not a Courtside sidecar"):
        read_sidecar(path)
    path.write_text('{"format": "courtside-sidecar", "version": true}')
    with pytest.raises(CourtsideError, match="no valid version"):
        read_sidecar(path)


def test_a_full_valid_sidecar_round_trips(tmp_path, cmu):
    path = tmp_path / "06_02.courtside.json"
    data = {**new_sidecar(cmu / "06_02.bvh"), "unit_scale": 0.05, "roles": {"left_hand": "LeftHand", "spine": ["A"]},
            "frames": 720, "fps": 120.0,
            "ball": {"source": "auto", "solved": True, "events": [[3, "release", "right"]], "unsolved": [[0, 2]],
                     "notes": ["n"]},
            "contacts": {"settings": ContactSettings().to_json(), "floor_plane": [0.0, 0.0, 0.1],
                         "intervals": {"left_foot": [[0, 4]]},
                         "overrides": [{"bone": "ball", "start": 1, "end": 2, "value": 0}]},
            "labels": {"edited": True, "segments": [{"label": "dribble", "start": 0, "end": 719}]},
            "phases": {"bones": ["left_foot"], "mean_frequency_hz": [None], "fit_rmse": [0.1]},
            "later": {"kept": [1, "two"]}}
    write_sidecar(path, data)
    assert read_sidecar(path) == data


@pytest.mark.parametrize("bad", [{"unit_scale": float("nan")}, {"phases": {"fit_rmse": [float("inf")]}},
                                 {"later": [float("nan")]}, {"labels": "x"}])
def test_writing_never_emits_nan_and_names_the_field(tmp_path, bad):
    path = tmp_path / "x.courtside.json"
    write_sidecar(path, {"labels": {"edited": False, "segments": []}})
    before = path.read_bytes()
    with pytest.raises(CourtsideError, match='field "') as info:
        write_sidecar(path, bad)
    assert str(path) in str(info.value)
    assert path.read_bytes() == before  # the old file stays
    json.loads(before)  # and it is strict JSON


def test_contact_settings_reject_non_finite_and_wrong_types():
    for bad in ({"foot_height": float("nan")}, {"foot_speed": "fast"}, {"ball_radius": -1}):
        with pytest.raises(CourtsideError, match="contact setting"):
            ContactSettings.from_json(bad)
    with pytest.raises(CourtsideError, match="must be an object"):
        ContactSettings.from_json([1, 2])


def test_load_clip_refuses_a_nan_unit_scale(tmp_path, cmu):
    shutil.copy2(cmu / "06_02.bvh", tmp_path / "06_02.bvh")
    side = tmp_path / "06_02.courtside.json"
    side.write_text(HEAD + '"unit_scale": NaN}')
    with pytest.raises(CourtsideError, match='field "unit_scale"'):
        load_clip(tmp_path / "06_02.bvh")


@pytest.mark.parametrize("field_text", ['"unit_scale": NaN', '"ball": "x"', '"labels": "x"',
                                        '"contacts": {"settings": [1]}'])
def test_analyze_command_refuses_and_leaves_the_sidecar(tmp_path, cmu, field_text):
    shutil.copy2(cmu / "09_01.bvh", tmp_path / "09_01.bvh")
    side = tmp_path / "09_01.courtside.json"
    side.write_text(HEAD + field_text + "}")
    before = side.read_bytes()
    run = subprocess.run([sys.executable, "-m", "courtside", "analyze", str(tmp_path / "09_01.bvh")], cwd=REPO,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 1
    assert "Traceback" not in run.stderr and f"{side}: field" in run.stderr, run.stderr
    assert side.read_bytes() == before
