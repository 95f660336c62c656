"""The atomic writers: a failure at any point leaves the previous file (or none) and no temporary file."""
from __future__ import annotations

import errno
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from addon.core.atomic import write_atomic, write_atomic_path
from addon.core.errors import CourtsideError

REPO = Path(__file__).resolve().parents[1]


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


def test_ordinary_failure_messages_say_no_space_left(tmp_path):
    """The translation path, anywhere (the real full disk is below, where a small filesystem can be mounted)."""
    target = tmp_path / "side.json"
    target.write_bytes(b"old")

    def disk_full(f):
        f.write(b"half")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(CourtsideError) as error:
        write_atomic(target, disk_full)
    assert str(error.value) == (f"{target}: cannot write the file (No space left on device); "
                                "any previous version of it is left intact")
    assert target.read_bytes() == b"old" and _listing(tmp_path) == ["side.json"]

    def path_disk_full(tmp):
        tmp.write_bytes(b"half")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(CourtsideError, match=r"\(No space left on device\)"):
        write_atomic_path(tmp_path / "x.usda", path_disk_full)
    assert _listing(tmp_path) == ["side.json"]


# -- a real full filesystem ---------------------------------------------------------------------------------

@pytest.fixture
def full_disk(tmp_path):
    """A 16 KiB tmpfs (root on Linux); skipped, saying why, where mounting is not permitted."""
    mount = tmp_path / "small"
    mount.mkdir()
    if not sys.platform.startswith("linux") or shutil.which("mount") is None:
        pytest.skip("a small filesystem needs Linux's mount")
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16k", "tmpfs", str(mount)], capture_output=True,
                          text=True)
    if made.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({made.stderr.strip() or made.returncode}); "
                    "test_ordinary_failure_messages_say_no_space_left covers the message")
    try:
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], check=False)


def _take(seconds=1.0):
    from addon.core.bundle import load_bundle
    from addon.core.control_curves import load_control_preset
    from addon.core.styles import get_style
    from addon.core.synthesis import synthesize

    return synthesize(load_bundle(REPO / "presets" / "models" / "default.npz"), load_control_preset("stop"),
                      seconds, get_style("subtle")).take


@pytest.mark.parametrize("ext", [".usda", ".usdc"])
def test_usd_on_a_full_disk_is_one_line_naming_the_file(full_disk, ext):
    pytest.importorskip("pxr")
    from addon.exporters.usd_skel import write_usd

    target = full_disk / f"take{ext}"
    with pytest.raises(CourtsideError) as error:
        write_usd(target, [_take()])
    assert str(error.value) == f"{target}: USD could not write the file (No space left on device)"
    assert _listing(full_disk) == []  # no half file, no temporary file


def test_bake_on_a_full_disk_prints_one_line(full_disk):
    pytest.importorskip("pxr")
    result = subprocess.run([sys.executable, "-m", "courtside", "bake", "--controls", "stop", "--seconds", "1",
                             "--out", str(full_disk), "--quiet"], cwd=REPO, capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 1
    assert result.stderr.splitlines() == [
        f"courtside bake: {full_disk / 'stop_seed0.usda'}: USD could not write the file (No space left on device)"]
    assert _listing(full_disk) == []


def test_sidecar_on_a_full_disk_keeps_the_old_one(full_disk):
    target = full_disk / "clip.courtside.json"
    write_atomic(target, lambda f: f.write(b"{}"))
    with pytest.raises(CourtsideError, match=r"^.*clip\.courtside\.json: cannot write the file \(No space left on "
                                             r"device\); any previous version of it is left intact$"):
        write_atomic(target, lambda f: f.write(b" " * 200_000))
    assert target.read_bytes() == b"{}" and _listing(full_disk) == ["clip.courtside.json"]


# -- temporary files of killed writers -----------------------------------------------------------------------

WRITER = r"""
import sys
from pathlib import Path
from addon.core.atomic import write_atomic, write_atomic_path

target, kind = Path(sys.argv[1]), sys.argv[2]

def hold():
    print("WRITING", flush=True)
    sys.stdin.readline()  # until told to go on, or killed

if kind == "file":
    write_atomic(target, lambda f: (f.write(b"from the child"), f.flush(), hold()))
else:
    def write(tmp):
        tmp.write_bytes(b"from the child")
        if kind == "pxr":  # USD saves through a temporary of its own: "<name without extension>.XXXXXX"
            tmp.with_name(tmp.stem + ".tRXoQj").write_bytes(b"pxr's own")
        hold()
    write_atomic_path(target, write)
print("DONE", flush=True)
"""


def _writer(target, kind):
    child = subprocess.Popen([sys.executable, "-c", WRITER, str(target), kind], cwd=REPO, stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert child.stdout.readline().strip() == "WRITING"
    return child


def _temporaries(folder):
    return sorted(p for p in _listing(folder) if p.startswith("."))


@pytest.mark.parametrize("kind, name", [("file", "clip.courtside.json"), ("path", "take.usda"),
                                        ("pxr", "take.usda")])
def test_the_next_write_removes_what_a_killed_writer_left(tmp_path, kind, name):
    target = tmp_path / name
    children = [_writer(target, kind) for _ in range(2)]
    for child in children:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    left = _temporaries(tmp_path)
    per_child = 2 if kind == "pxr" else 1
    assert len(left) == 2 * per_child and all(str(c.pid) in " ".join(left) for c in children)  # pid in the name
    other = tmp_path / f".other.json.{children[0].pid}-abcdefgh.tmp"  # another target's: not ours to remove
    other.write_bytes(b"x")
    if kind == "file":
        write_atomic(target, lambda f: f.write(b"new"))
    else:
        write_atomic_path(target, lambda tmp: tmp.write_bytes(b"new"))
    assert target.read_bytes() == b"new"
    assert _listing(tmp_path) == sorted([name, other.name])


@pytest.mark.parametrize("kind, name", [("file", "clip.courtside.json"), ("path", "take.usda")])
def test_a_live_writers_temporary_file_is_never_removed(tmp_path, kind, name):
    target = tmp_path / name
    child = _writer(target, kind)
    try:
        (mine,) = _temporaries(tmp_path)
        os.utime(tmp_path / mine, (0, 0))  # however old it looks
        if kind == "file":
            write_atomic(target, lambda f: f.write(b"parent"))
        else:
            write_atomic_path(target, lambda tmp: tmp.write_bytes(b"parent"))
        assert _temporaries(tmp_path) == [mine]
        out, _ = child.communicate("go on\n", timeout=60)
    finally:
        child.kill()
    assert child.returncode == 0 and "DONE" in out
    assert target.read_bytes() == b"from the child" and _listing(tmp_path) == [name]


def test_old_style_temporary_files_are_removed_once_stale(tmp_path):
    target = tmp_path / "a.usda"
    stale = [tmp_path / ".a.usda.k2j4h5g6.tmp", tmp_path / ".a.tmpk2j4h5g6.usda", tmp_path / ".a.tmpk2j4h5g6.usda1"]
    stale.append(tmp_path / ".a.usda.99999999999999999999-abcdefgh.tmp")  # a pid no process can have
    fresh = tmp_path / ".a.usda.zzzzzzzz.tmp"
    for p in [*stale, fresh]:
        p.write_bytes(b"x")
    for p in stale:
        os.utime(p, (0, 0))
    write_atomic(target, lambda f: f.write(b"new"))
    assert _listing(tmp_path) == sorted(["a.usda", fresh.name])
