"""Sidecars: round trip, damaged files, and a writer killed mid-save leaves the old file intact."""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from addon.core.errors import CourtsideError
from addon.core.sidecar import VERSION, new_sidecar, read_sidecar, sidecar_path, write_sidecar


def test_path_next_to_mocap_or_in_folder(tmp_path):
    assert sidecar_path(tmp_path / "06_02.bvh") == tmp_path / "06_02.courtside.json"
    assert sidecar_path("/x/06_02.bvh", tmp_path) == tmp_path / "06_02.courtside.json"


def test_round_trip(tmp_path, cmu):
    path = tmp_path / "06_02.courtside.json"
    data = {**new_sidecar(cmu / "06_02.bvh"), "roles": {"left_hand": "LeftHand"}}
    write_sidecar(path, data)
    back = read_sidecar(path)
    assert back["version"] == VERSION and back["roles"] == {"left_hand": "LeftHand"}
    assert back["source"]["file"] == "06_02.bvh" and len(back["source"]["sha1"]) == 40
    assert read_sidecar(tmp_path / "missing.courtside.json") is None
    assert [p.name for p in tmp_path.iterdir()] == ["06_02.courtside.json"]  # no temp files left
    assert path.stat().st_mode & 0o044  # readable by others like any file the user saves (not 0600)


@pytest.mark.parametrize("text,problem", [
    ("{not json", "not valid JSON"),
    ('{"format": "other"}', "not a Courtside sidecar"),
    ('{"format": "courtside-sidecar", "version": 99}', "newer than this Courtside"),
    ('{"format": "courtside-sidecar"}', "no valid version"),
])
def test_damaged_sidecars_are_errors(tmp_path, text, problem):
    path = tmp_path / "x.courtside.json"
    path.write_text(text)
    with pytest.raises(CourtsideError, match=problem) as info:
        read_sidecar(path)
    assert str(path) in str(info.value)


def test_unwritable_location_is_a_clear_error(tmp_path):
    target = tmp_path / "no such folder" / "x.courtside.json"
    with pytest.raises(CourtsideError, match="cannot write here") as info:
        write_sidecar(target, {})
    assert str(target) in str(info.value)
    blocker = tmp_path / "a file"
    blocker.write_text("")
    with pytest.raises(CourtsideError, match="cannot write"):
        write_sidecar(blocker / "x.courtside.json", {})


def test_folder_without_write_bits_is_refused_even_for_root(read_only_copy):
    target = read_only_copy / "06_02.courtside.json"
    with pytest.raises(CourtsideError, match="read-only folder") as info:
        write_sidecar(target, {})
    assert str(target) in str(info.value) and not target.exists()


def test_killed_writer_leaves_previous_sidecar_intact(tmp_path):
    path = tmp_path / "clip.courtside.json"
    previous = {"edited": True, "segments": [{"label": "stand", "start": 0, "end": 9}]}
    write_sidecar(path, {"labels": previous})
    # A writer that streams a large sidecar slowly; kill it while it is writing.
    script = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {os.getcwd()!r})
        import addon.core.sidecar as sc
        real_fdopen = sc.os.fdopen
        def slow_fdopen(*a, **k):
            f = real_fdopen(*a, **k)
            write = f.write
            def trickle(text):
                for i in range(0, len(text), 4096):
                    write(text[i:i + 4096]); f.flush(); time.sleep(0.01)
            f.write = trickle
            print("writing", flush=True)
            return f
        sc.os.fdopen = slow_fdopen
        segments = [{{"label": "move", "start": i, "end": i}} for i in range(100_000)]
        sc.write_sidecar({str(path)!r}, {{"labels": {{"edited": True, "segments": segments}}}})
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert json.loads(path.read_text())["labels"] == previous
    assert read_sidecar(path)["labels"] == previous
