"""The session guard in conftest: any file added, removed or changed under a tree is reported."""
from __future__ import annotations

import os

from conftest import tree_changes, tree_snapshot


def test_guard_sees_added_changed_and_removed_files(tmp_path):
    (tmp_path / "data").mkdir()
    clip = tmp_path / "data" / "06_02.bvh"
    clip.write_text("HIERARCHY\n")
    before = tree_snapshot(tmp_path)
    assert tree_changes(before, tree_snapshot(tmp_path)) == []

    (tmp_path / "data" / "06_02.courtside.json").write_text("{}")
    assert "added data/06_02.courtside.json" in tree_changes(before, tree_snapshot(tmp_path))

    (tmp_path / "data" / "06_02.courtside.json").unlink()
    clip.write_text("HIERARCHY\nROOT Hips\n")  # same name, new size
    changes = tree_changes(before, tree_snapshot(tmp_path))
    assert "changed data/06_02.bvh" in changes

    clip.write_text("HIERARCHY\n")  # same size again, but a new mtime
    os.utime(clip, ns=(0, before["data/06_02.bvh"][1] + 10**9))
    assert "changed data/06_02.bvh" in tree_changes(before, tree_snapshot(tmp_path))

    clip.unlink()
    assert "removed data/06_02.bvh" in tree_changes(before, tree_snapshot(tmp_path))
