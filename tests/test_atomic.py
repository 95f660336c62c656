"""The atomic writers: a failure at any point leaves the previous file (or none) and no temporary file."""
from __future__ import annotations

import pytest

from addon.core.atomic import write_atomic, write_atomic_path
from addon.core.errors import CourtsideError


def _listing(folder):
    return sorted(p.name for p in folder.iterdir())


def test_write_atomic_replaces_whole_or_not_at_all(tmp_path):
    target = tmp_path / "a.json"
    write_atomic(target, lambda f: f.write(b"old"))
    assert target.read_bytes() == b"old"

    def fails(f):
        f.write(b"half")
        raise ValueError("disk on fire")

    with pytest.raises(ValueError):
        write_atomic(target, fails)
    assert target.read_bytes() == b"old" and _listing(tmp_path) == ["a.json"]


def test_write_atomic_path_keeps_the_extension_for_format_picking_writers(tmp_path):
    target = tmp_path / "take.usda"
    seen = []

    def writer(tmp):
        seen.append(tmp)
        tmp.write_text("#usda 1.0\n")

    write_atomic_path(target, writer)
    assert target.read_text() == "#usda 1.0\n"
    assert seen[0].suffix == ".usda" and seen[0].parent == tmp_path and seen[0] != target
    assert _listing(tmp_path) == ["take.usda"]


@pytest.mark.parametrize("failure", ["raises", "writes nothing"])
def test_write_atomic_path_failure_leaves_the_old_file(tmp_path, failure):
    target = tmp_path / "scene.blend"
    target.write_bytes(b"previous")

    def writer(tmp):
        if failure == "raises":
            tmp.write_bytes(b"partial")
            (tmp.parent / f"{tmp.name}1").write_bytes(b"backup")  # what Blender leaves when it overwrites
            raise CourtsideError("the exporter failed", target)
        tmp.write_bytes(b"")

    with pytest.raises(CourtsideError) as error:
        write_atomic_path(target, writer)
    assert error.value.path == str(target)
    assert target.read_bytes() == b"previous"
    assert _listing(tmp_path) == ["scene.blend"]


def test_write_atomic_path_in_a_missing_folder_names_the_file(tmp_path):
    target = tmp_path / "missing" / "x.png"
    with pytest.raises(CourtsideError, match="cannot write here") as error:
        write_atomic_path(target, lambda tmp: tmp.write_bytes(b"png"))
    assert error.value.path == str(target)
