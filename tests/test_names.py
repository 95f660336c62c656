"""File names from data (issue 10 A): a preset's, style's or clip's name can never make a file outside
the chosen folder. `safe_component` is checked by creating the files for real; `courtside bake` and
`courtside demo` are run as a user runs them, with hostile presets, and the whole tmp_path is
listed afterwards."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from addon.core.errors import CourtsideError
from addon.core.names import MAX_BYTES, check_inside, file_in, safe_component
from addon.core.styles import Style, read_style, save_style

REPO = Path(__file__).resolve().parents[1]

HOSTILE = ["../../escaped", "..", ".", "...", "", "/", "\\", "/etc/passwd", "C:\\Windows\\evil", "a\\b/c",
           "..\\..\\up", "x\x00y", "\x00", "\n\t\r", ".hidden", "....//....//x", "  ", "CON", "con.json",
           "LPT1.usda", "nul ", "a" * 400, "é" * 300, "name\u202egpj.exe", "trail. . ", "a:b*c?d\"e<f>g|h"]


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.mark.parametrize("name", HOSTILE)
def test_a_hostile_name_becomes_one_plain_file_in_the_folder(tmp_path, name):
    folder = tmp_path / "a" / "b"
    folder.mkdir(parents=True)
    safe = safe_component(name)
    assert safe and os.path.basename(safe) == safe and Path(safe).name == safe
    assert not any(c in safe for c in '/\\\x00:*?"<>|') and not any(ord(c) < 32 for c in safe)
    assert not safe.startswith(".") and not safe.endswith((".", " ")) and ".." not in safe
    assert len(safe.encode("utf-8")) <= MAX_BYTES
    assert safe.split(".")[0].upper() not in {"CON", "PRN", "AUX", "NUL", "LPT1", "COM1"}
    (folder / safe).write_text("x")  # the operating system agrees it is one file, right here
    assert _files(tmp_path) == {"a", "a/b", f"a/b/{safe}"}


@pytest.mark.parametrize("name", ["dribble_forward", "showcase", "06_02@30hz", "Ñandú 2", "loose-v2.1", "my style"])
def test_ordinary_names_are_kept(name):
    assert safe_component(name) == name


def test_empty_results_take_the_fallback():
    assert safe_component("...", fallback="controls") == "controls"
    assert safe_component("", fallback="../bad") == "bad"  # the fallback is made safe too
    assert safe_component("/", fallback="") == "untitled"
    assert safe_component(None) == "untitled"


def test_truncation_keeps_whole_characters():
    safe = safe_component("é" * 300)
    assert len(safe.encode("utf-8")) <= MAX_BYTES and set(safe) == {"é"}


def test_check_inside_refuses_paths_that_leave_the_folder(tmp_path):
    folder = tmp_path / "out"
    folder.mkdir()
    assert check_inside(folder, folder / "x.usda") == folder / "x.usda"
    for bad in (folder / ".." / "x.usda", Path("/tmp/x.usda"), folder / "..", folder / "sub" / ".." / ".." / "x"):
        with pytest.raises(CourtsideError, match="would leave the folder"):
            check_inside(folder, bad)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (folder / "link").symlink_to(outside, target_is_directory=True)
    with pytest.raises(CourtsideError, match="would leave the folder"):
        check_inside(folder, folder / "link" / "x.usda")
    # a link *as the file* is fine: the atomic rename replaces the link, never what it points at
    (folder / "file_link").symlink_to(outside / "target")
    assert check_inside(folder, folder / "file_link")
    assert file_in(folder, "../../x", ".usda") == folder / "x.usda"


@pytest.mark.parametrize("name", ["../../escaped", "/abs/olute", "a\\b", "x\x00y", "...", "CON"])
def test_save_style_writes_inside_the_folder_and_keeps_the_name(tmp_path, name):
    folder = tmp_path / "styles"
    path = save_style(Style(name=name, seed=3, amplitude=0.5), folder)
    assert path.parent == folder and _files(tmp_path) == {"styles", f"styles/{path.name}"}
    assert read_style(path).name == name  # the preset keeps its own name; only the file name is safe


# -- the command lines -------------------------------------------------------------------------------------

def courtside(*args, cwd):
    return subprocess.run([sys.executable, "-m", "courtside", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=600, env={**os.environ, "PYTHONPATH": str(REPO)})


def _preset(folder: Path, file: str, name: str) -> Path:
    path = folder / file
    path.write_text(json.dumps({"name": name, "duration": 0.5, "keys": [{"time": 0.0, "move_x": 0.5}]}))
    return path


def test_bake_with_hostile_preset_names_writes_only_into_out(tmp_path):
    work = tmp_path / "a" / "b" / "c"
    presets = work / "presets"
    presets.mkdir(parents=True)
    names = ["../../escaped", str(tmp_path / "absolute"), "..\\..\\back", "sl/ash", "nul\x00byte", "...", ".dots"]
    files = [_preset(presets, f"p{i}.json", n) for i, n in enumerate(names)]
    # what an unchecked bake would replace with --overwrite: must stay as it is
    (tmp_path / "a" / "escaped_seed0.usda").write_text("precious")
    before = _files(tmp_path)
    result = courtside("bake", "--controls", *files, "--seconds", "0.3", "--out", work / "out", "--overwrite",
                       "--quiet", cwd=work)
    assert result.returncode == 0, result.stderr
    written = sorted(p.name for p in (work / "out").iterdir())
    absolute = safe_component(str(tmp_path / "absolute"))  # "tmp_pytest-..._absolute": a plain name
    assert written == sorted(["escaped_seed0.usda", f"{absolute}_seed0.usda", "back_seed0.usda", "sl_ash_seed0.usda",
                              "nul_byte_seed0.usda", "controls_seed0.usda", "dots_seed0.usda"])
    assert _files(tmp_path) - before == {"a/b/c/out"} | {f"a/b/c/out/{n}" for n in written}
    assert (tmp_path / "a" / "escaped_seed0.usda").read_text() == "precious"


def test_demo_with_a_hostile_preset_name_stays_in_out(tmp_path):
    """Stops at the existing-file check, before Blender: the file it names is inside --out."""
    out = tmp_path / "deep" / "out"
    out.mkdir(parents=True)
    preset = _preset(tmp_path, "hostile.json", "../../escaped")
    (out / "escaped.usda").write_text("mine")
    before = _files(tmp_path)
    result = courtside("demo", "--controls", preset, "--out", out, "--no-render", cwd=tmp_path)
    assert result.returncode == 1
    assert f"{out / 'escaped.usda'}: exists; pass --overwrite" in result.stderr
    assert _files(tmp_path) == before and (out / "escaped.usda").read_text() == "mine"


@pytest.mark.blender
@pytest.mark.slow
def test_demo_run_with_a_hostile_preset_name_writes_only_into_out(tmp_path):
    out = tmp_path / "deep" / "out"
    preset = _preset(tmp_path, "hostile.json", str(tmp_path / "absolute"))
    before = _files(tmp_path)
    result = courtside("demo", "--controls", preset, "--out", out, "--no-render", "--seconds", "0.5", cwd=tmp_path)
    assert result.returncode == 0, result.stderr + result.stdout
    stem = safe_component(str(tmp_path / "absolute"))
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{stem}{s}" for s in (".blend", ".exr", ".usda"))
    assert _files(tmp_path) - before == {"deep", "deep/out"} | {f"deep/out/{p.name}" for p in out.iterdir()}
    assert re.search(r"real time \(machine (busy|mostly idle): load [\d.]+ on \d+ cores?\)", result.stdout)
