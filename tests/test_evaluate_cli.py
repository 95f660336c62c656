"""`courtside evaluate` on a short run (one preset, one style, one seed, 2 s), as a user runs it: the
report has every metric and check, with finite numbers, for each model given."""
from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from courtside.commands.evaluate import CHECKS, ROWS

REPO = Path(__file__).resolve().parents[1]
MODEL = REPO / "presets" / "models" / "default.npz"
# Rows without a value in this short run: a 2 s dribble has no move step (t90) and no start from
# standing (start_rise), no shot (the shot rows), and one seed of one style has nothing to compare
# (diversity).
UNMEASURED = {"t90_s", "diversity_cm", "pose_diversity_cm", "start_rise_s", "shot_ok_pct", "shot_ok_kept_pct"}


def courtside(*args):
    return subprocess.run([sys.executable, "-m", "courtside", *map(str, args)], cwd=REPO, capture_output=True,
                          text=True, timeout=600)


def test_a_short_evaluation_reports_every_metric_for_two_models(tmp_path, cmu):
    second = tmp_path / "models" / "default.npz"  # the same bundle under another folder: a second column
    second.parent.mkdir()
    shutil.copy(MODEL, second)
    out = tmp_path / "report"
    result = courtside("evaluate", "--model", MODEL, "--model", second, "--library", cmu, "--presets", "shot",
                       "--styles", "subtle", "--seeds", "1", "--seconds", "2", "--out", out, "--quiet")
    assert result.returncode == 0, result.stderr + result.stdout
    report = (out / "report.md").read_text()
    for name in ("control.png", "quality.png", "styles.png", "results.json"):
        assert (out / name).stat().st_size > 0
    assert "| metric | unit | held-out mocap | default | models/default |" in report
    assert "| foot skating / held-out mocap's | x | 1.00 |" in report  # mocap against itself
    for key, label, unit, _ in ROWS:
        line = next(row for row in report.splitlines() if row.startswith(f"| {label} | {unit} |"))
        cells = [c.strip() for c in line.strip("|").split("|")][3:]
        assert len(cells) == 2
        if key not in UNMEASURED:
            assert all(math.isfinite(float(c)) for c in cells), line
    for _, label, _ in CHECKS:
        line = next(row for row in report.splitlines() if row.startswith(f"| {label} |"))
        assert re.search(r"(pass|fail|n/a)", line), line
    results = json.loads((out / "results.json").read_text())
    assert set(results) == {"default", "models/default"}
    runs = results["default"]["runs"]
    assert {(r["preset"], r["style"]) for r in runs} == {("shot", "none"), ("shot", "subtle")}
    # One bundle twice: the same numbers in both columns (synthesis is deterministic).
    assert results["default"]["summary"] == results["models/default"]["summary"]
    # The shot preset presses shoot at 2.3 s: in 2 s there is no shot to judge, and the check says so.
    assert all("shot_ok" not in r for r in runs)
    assert re.search(r"\| shot: .* \| - n/a \| - n/a \|", report)
    assert "held-out mocap (split by clip): 06_05, 06_07" in report.lower()
    # Paired run by run against the first column: the same bundle differs by nothing, a tie.
    paired = results["models/default"]["paired_against_first"]
    assert paired["contact_gap_cm"]["mean"] == 0.0 and paired["contact_gap_cm"]["runs"] == 2
    assert "## Paired against `default`" in report
    assert "models/default against default, paired: skating_m_s tie (+0)" in result.stdout
    assert re.search(r"\| models/default \| foot skating .* \| 0 / 0 \| tie \(within the spread\) \|", report)


@pytest.mark.blender
def test_contact_sheets_are_rendered_and_linked_from_the_report(tmp_path, cmu):
    out = tmp_path / "report"
    result = courtside("evaluate", "--library", cmu, "--presets", "dribble_forward", "--styles", "none",
                       "--seeds", "1", "--seconds", "2", "--out", out, "--contact-sheets", "--quiet")
    assert result.returncode == 0, result.stderr + result.stdout
    sheet = out / "sheet_default_dribble_forward.png"
    assert sheet.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"]({sheet.name})" in (out / "report.md").read_text()


def test_the_summary_counts_lost_balls_and_the_shot_form_of_the_runs_that_kept_the_ball():
    from types import SimpleNamespace

    from addon.core.evaluation import harness

    measures = [{"apex_gap_cm": 1.0, "shot_ok": 1.0}, {"apex_gap_cm": 30.0, "shot_ok": 0.0},
                {"apex_gap_cm": 2.0, "shot_ok": 0.0}, {"apex_gap_cm": 0.5}, {"apex_gap_cm": float("nan")}]
    runs = [SimpleNamespace(measures=m) for m in measures]
    out = harness.summary(runs, {})
    assert out["lost_ball_pct"] == pytest.approx(20.0)  # 1 of 5 (no bounce top measured is no loss)
    assert out["shot_ok_pct"] == pytest.approx(100 / 3)
    assert out["shot_ok_kept_pct"] == pytest.approx(50.0)
    assert out["shot_ok_min"] == 0.0
