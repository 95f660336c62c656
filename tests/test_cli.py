"""The `courtside` command line, run as a user runs it (a subprocess)."""
import json
import os
import subprocess
import sys

import pytest

from addon.core.sidecar import read_sidecar

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def courtside(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "courtside", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def test_inspect_json_keys_and_exit_codes(cmu, tmp_path):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT a\n{\nOFFSET 0 0\n")
    result = courtside("inspect", "--json", cmu / "06_02.bvh", bad)
    assert result.returncode == 1
    good, broken = json.loads(result.stdout)
    assert {"path", "frames", "fps", "joints", "unit_scale", "tpose_frame", "height_m", "roles",
            "mirror_pairs"} <= set(good)
    assert good["frames"] == 721 and good["fps"] == 120 and good["joints"] == 31 and good["tpose_frame"] == 0
    assert good["unit_scale"] == pytest.approx(0.0254 / 0.45) and 1.4 < good["height_m"] < 1.9
    assert broken == {"path": str(bad), "error": "OFFSET needs 3 numbers, found 2", "line": 4}
    assert courtside("inspect", cmu / "06_02.bvh").returncode == 0


def test_analyze_writes_sidecars_and_plots(cmu, tmp_path):
    result = courtside("analyze", cmu / "06_02.bvh", cmu / "06_14.bvh", "--sidecar-dir", tmp_path / "side",
                       "--plot", tmp_path / "plots")
    assert result.returncode == 0, result.stderr
    assert "Dribble" in result.stdout and "Shoot" in result.stdout  # the Table 1 statistics
    side = read_sidecar(tmp_path / "side" / "06_02.courtside.json")
    assert side["labels"]["segments"] and not side["labels"]["edited"]
    assert side["contacts"]["intervals"]["right_hand"] and side["ball"]["solved"]
    assert (tmp_path / "plots" / "06_02.png").stat().st_size > 10_000
    assert sorted(os.listdir(cmu)) == sorted(p.name for p in cmu.iterdir())  # nothing was added there
    assert not any(p.name.endswith(".courtside.json") for p in cmu.iterdir())


def test_analyze_refuses_read_only_folders(cmu, tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    (folder / "06_02.bvh").write_bytes((cmu / "06_02.bvh").read_bytes())
    folder.chmod(0o555)
    try:
        result = courtside("analyze", folder / "06_02.bvh")
    finally:
        folder.chmod(0o755)
    assert result.returncode == 1 and "read-only" in result.stderr and "--sidecar-dir" in result.stderr
    assert sorted(p.name for p in folder.iterdir()) == ["06_02.bvh"]


def test_analyze_missing_roles_is_a_clear_error_and_writes_nothing(cmu, tmp_path):
    text = (cmu / "06_02.bvh").read_text().replace("LeftHand", "LeftPaw").replace("RightHand", "RightPaw")
    (tmp_path / "paws.bvh").write_text(text)
    result = courtside("analyze", tmp_path / "paws.bvh")
    assert result.returncode == 1
    assert "paws.bvh" in result.stderr and "left_hand" in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paws.bvh"]


def test_analyze_contact_thresholds_from_the_command_line(cmu, tmp_path):
    result = courtside("analyze", cmu / "06_02.bvh", "--sidecar-dir", tmp_path, "--foot-height", "0.001")
    assert result.returncode == 0, result.stderr
    side = read_sidecar(tmp_path / "06_02.courtside.json")
    assert side["contacts"]["settings"]["foot_height"] == 0.001
    assert side["contacts"]["intervals"]["left_foot"] == []  # nothing is within a millimetre of the floor


def _first_frames(source, target, frames):
    """A BVH of the first `frames` motion frames of `source` (the same hierarchy)."""
    lines = source.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.strip().startswith("Frame Time"))
    header = [f"Frames: {frames}" if line.strip().startswith("Frames:") else line for line in lines[:start + 1]]
    target.write_text("\n".join(header + lines[start + 1:start + 1 + frames]) + "\n")
    return target


def test_analyze_a_clip_too_short_for_phases_still_reports_and_plots(cmu, tmp_path):
    short = _first_frames(cmu / "06_02.bvh", tmp_path / "short.bvh", 56)  # under the 61 frames phases need
    result = courtside("analyze", short, "--plot", tmp_path / "plots")
    assert result.returncode == 0, result.stderr
    assert "phases: missing" in result.stdout
    side = read_sidecar(tmp_path / "short.courtside.json")
    assert side["phases"]["missing"] and side["labels"]["segments"] is not None
    assert (tmp_path / "plots" / "short.png").stat().st_size > 10_000
