"""Shared test fixtures. The CMU mocap is read from ../shared/data/cmu; its absence is a failure.

../shared is read-only data for the tests whatever its permissions (CI's copy has no write bits, a
normal checkout has them): a test that needs to write next to a clip copies it to tmp_path first
(`cmu_copy`, `read_only_copy`). The session guard below fails the run when anything under
../shared was added, removed or changed.
"""
from __future__ import annotations

import os
import shutil
import stat
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
CMU = SHARED / "data" / "cmu"


# -- ../shared stays as it was ---------------------------------------------------------------------

def tree_snapshot(root: Path) -> dict[str, tuple[int, int, int]]:
    """Relative path -> (size, mtime_ns, mode) of every file and folder under `root` (links not followed)."""
    out: dict[str, tuple[int, int, int]] = {}
    if not root.is_dir():
        return out
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            path = Path(folder) / name
            try:
                st = path.lstat()
            except OSError:
                continue
            size = 0 if stat.S_ISDIR(st.st_mode) else st.st_size  # a folder's size changes with its entries
            out[str(path.relative_to(root))] = (size, st.st_mtime_ns, st.st_mode)
    return out


def tree_changes(before: dict, after: dict) -> list[str]:
    """Human-readable differences between two snapshots; empty when nothing changed."""
    added = sorted(set(after) - set(before))
    removed = sorted(set(before) - set(after))
    changed = sorted(k for k in set(before) & set(after) if before[k] != after[k])
    return ([f"added {k}" for k in added] + [f"removed {k}" for k in removed]
            + [f"changed {k}" for k in changed])


def pytest_sessionstart(session):
    session.config._shared_snapshot = tree_snapshot(SHARED)


def pytest_sessionfinish(session, exitstatus):
    session.config._courtside_session = session  # its final exit status, for pytest_unconfigure
    before = getattr(session.config, "_shared_snapshot", None)
    if before is None:
        return
    changes = tree_changes(before, tree_snapshot(SHARED))
    if changes:
        shown = "\n  ".join(changes[:20]) + (f"\n  ... {len(changes) - 20} more" if len(changes) > 20 else "")
        reporter = session.config.pluginmanager.get_plugin("terminalreporter")
        message = f"tests changed {SHARED} (tests must never write there; copy to tmp_path):\n  {shown}"
        if reporter is not None:
            reporter.write("\n")
            reporter.write_line(f"ERROR: {message}", red=True, bold=True)
        else:
            print(f"ERROR: {message}")
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


# -- The CMU clips ------------------------------------------------------------------------------------

@pytest.fixture(scope="session")
def cmu() -> Path:
    """The shared CMU folder: read it, never write into it (imports and analyses write sidecars)."""
    if not (CMU / "06_02.bvh").is_file():
        pytest.fail(f"CMU mocap not found at {CMU}: the tests need ../shared/data/cmu beside the repo")
    return CMU


def copy_clips(source: Path, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for path in sorted(source.glob("*.bvh")):
        shutil.copyfile(path, folder / path.name)
    return folder


@pytest.fixture(scope="module")
def cmu_copy(tmp_path_factory, cmu) -> Path:
    """A writable copy of every CMU clip (one per test module), for operators that write sidecars
    next to the mocap."""
    return copy_clips(cmu, tmp_path_factory.mktemp("cmu_copy"))


@pytest.fixture()
def read_only_copy(tmp_path, cmu):
    """A copy of the CMU clips in a folder without write bits (like CI's ../shared); writable again
    afterwards so pytest can clean it up."""
    folder = copy_clips(cmu, tmp_path / "read_only")
    folder.chmod(0o555)
    yield folder
    folder.chmod(0o755)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """Under bpy 4.2 / 4.5 the process cannot exit by itself once the add-on was registered (a crash
    or a hang in bpy's exit handler, see courtside.blender_session.leave): leave with pytest's status."""
    import sys

    if "bpy" in sys.modules:
        from courtside.blender_session import leave

        session = getattr(config, "_courtside_session", None)
        leave(int(session.exitstatus) if session is not None else 0)

