"""`courtside evaluate --out DIR [--model BUNDLE ...]`: how good is a network's motion, in numbers.

Each model bundle drives every chosen control preset x style (and no style) x seed through
`core.synthesis`; the motion is measured by `core.evaluation` against held-out mocap clips (split
by clip: the bundle's validation clips unless `--held-out` names others), read from a temporary
copy of `--library`. Writes `report.md` (one column per model, beside the held-out mocap), PNG
plots, `results.json`, and with `--contact-sheets` a Workbench contact sheet per preset and model.
docs/evaluation.md defines every number.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from .synthesize import DEFAULT_MODEL

NAME = "evaluate"
HELP = "Measure a network's motion (feet, ball, control, plausibility) on presets x styles x seeds against held-out mocap"
DEFAULT_LIBRARY = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "cmu"
DEFAULT_OUT = Path("courtside_evaluation")
NONE_STYLE = "none"
SHEET_CELLS = 8

# The report's rows: (key, label, unit, format). Means over every run of a model unless they say.
ROWS = (
    ("skating_m_s", "foot skating (each foot's own floor)", "m/s", ".3f"),
    ("skating_ratio", "foot skating / held-out mocap's", "x", ".2f"),
    ("penetration_cm", "foot penetration below the floor", "cm", ".2f"),
    ("float_cm", "planted foot above mocap's resting height", "cm", ".2f"),
    ("planted_toe_cm", "planted toe-end height", "cm", ".1f"),
    ("jerk", "jerk, mean over joints and frames", "m/s^3", ".0f"),
    ("jerk_ratio", "jerk / held-out mocap's", "x", ".2f"),
    ("jerk_peak_ratio", "jerk 99th percentile / mocap's", "x", ".2f"),
    ("bone_length_var_pct", "bone length variation (max)", "%", ".1e"),
    ("contact_gap_cm", "palm to ball surface at catches and pushes", "cm", ".1f"),
    ("contact_gap_max_cm", "... the largest", "cm", ".1f"),
    ("contact_gap_median_cm", "... the median (per run)", "cm", ".1f"),
    ("contact_far_pct", "... events with the palm 10 cm+ off the ball", "% events", ".1f"),
    ("apex_gap_cm", "palm to ball at the top of each bounce", "cm", ".1f"),
    ("lost_ball_pct", "runs that lose the ball (bounce tops 10 cm+ off the palm)", "% runs", ".1f"),
    ("ball_in_torso_pct", "ball inside the torso capsule", "% frames", ".1f"),
    ("ball_in_leg_pct", "ball overlapping a leg bone", "% frames", ".1f"),
    ("reversals_per_min", "mid-air ball reversals, no hand near", "/min", ".1f"),
    ("velocity_rmse_m_s", "velocity RMSE against the command", "m/s", ".3f"),
    ("facing_rmse_deg", "facing RMSE against the command", "deg", ".1f"),
    ("turn_error_deg", "total turn against the commanded turn", "deg", ".0f"),
    ("t90_s", "time to 90 % of a move step (mean)", "s", ".2f"),
    ("start_rise_s", "start from standing: 10 to 90 % of the speed it reaches", "s", ".2f"),
    ("diversity_cm", "diversity across seeds (styled runs)", "cm", ".1f"),
    ("pose_diversity_cm", "... of the pose about the root", "cm", ".1f"),
    ("pose_nearest_cm", "nearest training pose (joint RMS)", "cm", ".2f"),
    ("plausibility", "pose plausibility: nearest / held-out mocap's", "x", ".2f"),
    ("tpose_pct", "T-pose-like frames", "% frames", ".2f"),
    ("arms_level_deg", "closest both upper arms came to level (worst run)", "deg", ".0f"),
    ("arms_level_s", "longest both arms level (worst)", "s", ".2f"),
    ("tpose_closest_deg", "closest both arms came to a T-pose (worst)", "deg", ".0f"),
    ("crouch_pct", "crouch-collapse frames", "% frames", ".2f"),
    ("lowest_hips_ratio", "lowest hips / standing hips (worst run)", "x", ".2f"),
    ("stooped_s", "longest stooped crouch (worst)", "s", ".2f"),
    ("shot_ok_pct", "shots with hands above head and a knee dip", "% runs", ".0f"),
    ("shot_ok_kept_pct", "... of the runs that kept the ball", "% runs", ".0f"),
)
# The issue's "must be measured" checks: (key in the summary, label, passes(value)).
CHECKS = (
    ("tpose_pct_max", "no T-pose-like frames (worst run, %)", lambda v: v == 0),
    ("crouch_pct_max", "no crouch-collapse frames (worst run, %)", lambda v: v == 0),
    ("ball_in_leg_pct_max", "ball in a leg under 2 % (worst run, %)", lambda v: v < 2),
    ("midair_reversals_total", "no mid-air ball reversal (all runs)", lambda v: v == 0),
    ("skating_ratio_max", "skating within 1.5x mocap's (worst run)", lambda v: v <= 1.5),
    ("t90_max_s", "move step to 90 % under 0.6 s (worst, s)", lambda v: v < 0.6),
    ("velocity_rmse_vs_none_max", "styled velocity RMSE at most 1.5x none (worst)", lambda v: v <= 1.5),
    ("shot_ok_min", "shot: hands above head, knee dip (every run)", lambda v: v == 1),
)
# Paired against the first model, run by run (lower is better for each): is a difference more than
# the run-to-run spread?
PAIRED = ("skating_m_s", "contact_gap_cm", "plausibility", "apex_gap_cm", "velocity_rmse_m_s", "t90_s")
DETAIL = ("skating_m_s", "float_cm", "jerk_peak_ratio", "contact_gap_cm", "apex_gap_cm", "ball_in_leg_pct",
          "midair_reversals", "velocity_rmse_m_s", "facing_rmse_deg", "turn_error_deg", "t90_s", "travelled_m", "commanded_m",
          "diversity_cm", "plausibility", "tpose_pct", "tpose_closest_deg", "crouch_pct", "stooped_s",
          "hands_above_head_cm", "knee_dip_cm")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", action="append", metavar="BUNDLE",
                        help="model bundle (.npz), repeat to compare side by side (default presets/models/default.npz)")
    parser.add_argument("--library", type=Path, default=DEFAULT_LIBRARY, metavar="DIR",
                        help="mocap folder with the held-out and training clips (read from a temporary copy; "
                             "default ../shared/data/cmu)")
    parser.add_argument("--held-out", nargs="+", metavar="CLIP", help="held-out clip names (default: each bundle's "
                        "validation clips)")
    parser.add_argument("--presets", nargs="+", metavar="NAME", help="control presets (default: every shipped one)")
    parser.add_argument("--styles", nargs="+", metavar="NAME",
                        help=f"styles; '{NONE_STYLE}' is no style (default: every shipped one and {NONE_STYLE})")
    parser.add_argument("--seeds", type=int, default=3, metavar="N", help="seeds per style (default 3)")
    parser.add_argument("--seconds", type=float, metavar="S", help="at most this long per preset (default: its duration)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, metavar="DIR", help="report folder (default "
                        f"./{DEFAULT_OUT})")
    parser.add_argument("--contact-sheets", action="store_true", help="a Workbench contact sheet per preset and model")
    parser.add_argument("--quiet", action="store_true", help="print only the summary")


def _fail(message: str) -> int:
    print(f"courtside evaluate: {message}", file=sys.stderr)
    return 1


def run(args: argparse.Namespace) -> int:
    from addon.core.bundle import load_bundle
    from addon.core.control_curves import control_presets, load_control_preset
    from addon.core.errors import CourtsideError
    from addon.core.evaluation import harness
    from addon.core.styles import get_style, load_styles

    if args.seeds < 1 or (args.seconds is not None and not 0 < args.seconds <= 600):
        return _fail("--seeds must be at least 1 and --seconds in (0, 600]")
    try:
        presets = [load_control_preset(n) for n in (args.presets or sorted(control_presets()))]
        names = args.styles or [NONE_STYLE] + sorted(load_styles())
        styles = [harness.NO_STYLE if n == NONE_STYLE else get_style(n) for n in names]
        if harness.NO_STYLE not in styles:  # the ratios to no style need it
            styles.insert(0, harness.NO_STYLE)
        args.out.mkdir(parents=True, exist_ok=True)
        models = {}
        for path in args.model or [str(DEFAULT_MODEL)]:
            bundle = load_bundle(path)
            label = _label(Path(path), models, (bundle.metadata.get("network") or {}).get("architecture") or "lmp")
            say = (lambda text: None) if args.quiet else (lambda text, label=label: print(f"  {label}: {text}"))
            started = time.perf_counter()
            mocap = harness.load_mocap(args.library, bundle, args.held_out)
            runs = harness.evaluate_runs(bundle, presets, styles, args.seeds, args.seconds, mocap, say)
            groups = harness.group_measures(runs)
            models[label] = {"path": str(path), "mocap": mocap, "runs": runs, "groups": groups,
                             "summary": harness.summary(runs, groups), "seconds": time.perf_counter() - started}
        for label, diffs in paired(models).items():  # once, for the report, results.json and the summary
            models[label]["paired"] = diffs
        if args.contact_sheets:
            _contact_sheets(args.out, models)
        report = write_report(args.out, models, presets, styles, args)
    except CourtsideError as exc:
        return _fail(str(exc))
    except OSError as exc:
        return _fail(f"{exc.filename or args.out}: {exc.strerror or exc}")
    print(summary_text(models))
    print(f"report: {report.resolve()}")
    return 0


def _label(path: Path, taken: dict, architecture: str = "lmp") -> str:
    """The bundle's column: its file name, with a baseline's architecture (mann, pfnn, mlp) unless it says it."""
    label = path.stem
    label = label if label not in taken else f"{path.parent.name}/{path.stem}"
    return label if architecture == "lmp" or architecture in label else f"{label} ({architecture})"


def _verdict(value, ok, good: str, bad: str) -> str:
    """A check's verdict; a check with nothing to measure (no shot, no move step) says so."""
    return "n/a" if not math.isfinite(value) else (good if ok(value) else bad)


def _fmt(value, spec: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return format(value, spec)


def summary_text(models: dict) -> str:
    labels = list(models)
    first = models[labels[0]]["mocap"]
    lines = [f"{'metric':48} {'mocap':>9} " + " ".join(f"{m[:12]:>12}" for m in labels)]
    for key, label, unit, spec in ROWS:
        values = " ".join(f"{_fmt(models[m]['summary'].get(key), spec):>12}" for m in labels)
        lines.append(f"{label + ' (' + unit + ')':48.48} {_fmt(first.measures.get(key), spec):>9} {values}")
    for key, label, ok in CHECKS:
        cells = []
        for m in labels:
            v = models[m]["summary"].get(key, float("nan"))
            cells.append(f"{_fmt(v, '.2f') + ' ' + _verdict(v, ok, 'ok', 'NO'):>12}")
        lines.append(f"{label:48.48} {'':>9} " + " ".join(cells))
    for m in labels[1:]:  # each further model against the first, run by run
        verdicts = [f"{key} {_verdict_word(d)} ({_fmt(d['mean'], '+.3g')})" for key, d in models[m]["paired"].items()]
        lines.append(f"{m} against {labels[0]}, paired: " + ", ".join(verdicts))
    return "\n".join(lines)


def _verdict_word(d: dict) -> str:
    """A paired difference's verdict (lower is better): better / worse when its interval leaves out 0."""
    if not d["runs"]:
        return "n/a"
    return "better" if d["high"] < 0 else "worse" if d["low"] > 0 else "tie"


def write_report(out: Path, models: dict, presets, styles, args) -> Path:
    from addon.core.atomic import write_text_atomic

    plots = _plots(out, models)
    labels = list(models)
    first = models[labels[0]]["mocap"]
    listed = ", ".join(f"`{m}` ({models[m]['path']})" for m in labels)
    md = ["# Courtside motion evaluation", "",
          f"Models: {listed}. "
          f"Presets: {', '.join(c.name for c in presets)}. Styles: {', '.join(s.name for s in styles)}; "
          f"{args.seeds} seed(s) each (a style without noise runs once). "
          f"Seconds per preset: {args.seconds or 'its duration'}.", "",
          f"Held-out mocap (split by clip): {', '.join(first.clip_names)}; training poses from "
          f"{len(first.trained_on)} clips (and their mirrors). " + " ".join(first.notes), "",
          "## Summary (means over every preset x style x seed)", "",
          "| metric | unit | held-out mocap | " + " | ".join(labels) + " |",
          "|---|---|---:|" + "---:|" * len(labels)]
    for key, label, unit, spec in ROWS:
        md.append(f"| {label} | {unit} | {_fmt(first.measures.get(key), spec)} | "
                  + " | ".join(_fmt(models[m]["summary"].get(key), spec) for m in labels) + " |")
    md += ["", "## Checks (the issue's \"must be measured\")", "",
           "| check | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for key, label, ok in CHECKS:
        cells = []
        for m in labels:
            v = models[m]["summary"].get(key, float("nan"))
            cells.append(f"{_fmt(v, '.2f')} {_verdict(v, ok, 'pass', '**fail**')}")
        md.append(f"| {label} | " + " | ".join(cells) + " |")
    md += _paired_section(models, labels)
    md += ["", "## Styles against no style (mean over presets; ratio of the style's value to no style's)", "",
           "| model | style | velocity RMSE | facing RMSE | t90 | diversity (cm) |", "|---|---|---:|---:|---:|---:|"]
    for m in labels:
        for style in styles:
            rows = [g for (p, s), g in models[m]["groups"].items() if s == style.name]
            mean = {k: _nanmean([r.get(k) for r in rows]) for k in
                    ("velocity_rmse_m_s_vs_none", "facing_rmse_deg_vs_none", "t90_s_vs_none", "diversity_cm")}
            md.append(f"| {m} | {style.name} | {_fmt(mean['velocity_rmse_m_s_vs_none'], '.2f')} | "
                      f"{_fmt(mean['facing_rmse_deg_vs_none'], '.2f')} | {_fmt(mean['t90_s_vs_none'], '.2f')} | "
                      f"{_fmt(mean['diversity_cm'], '.1f')} |")
    for m in labels:
        md += ["", f"## `{m}`: every preset x style (seed means)", "",
               "| preset | style | " + " | ".join(DETAIL) + " |", "|---|---|" + "---:|" * len(DETAIL)]
        for (preset, style), g in models[m]["groups"].items():
            md.append(f"| {preset} | {style} | " + " | ".join(_fmt(g.get(k), ".3g") for k in DETAIL) + " |")
    md += ["", "## Plots", ""] + [f"![{p.stem}]({p.name})" for p in plots]
    sheets = sorted(out.glob("sheet_*.png")) if args.contact_sheets else []
    md += [f"![{p.stem}]({p.name})" for p in sheets]
    path = out / "report.md"
    write_text_atomic(path, "\n".join(md) + "\n")
    results = {m: {"path": models[m]["path"], "summary": models[m]["summary"],
                   "mocap": models[m]["mocap"].measures, "held_out": models[m]["mocap"].clip_names,
                   "runs": [{"preset": r.preset, "style": r.style, "seed": r.seed, **r.measures}
                            for r in models[m]["runs"]]} for m in labels}
    for m in labels[1:]:
        results[m]["paired_against_first"] = models[m]["paired"]
    write_text_atomic(out / "results.json", json.dumps(results, indent=1, default=_json_number))
    return path


def paired(models: dict) -> dict:
    """label -> key -> `metrics.paired_difference` of each further model against the first, over
    the runs both have (the same preset x style x seed)."""
    from addon.core.evaluation.metrics import paired_difference

    by_run = {m: {(r.preset, r.style, r.seed): r.measures for r in model["runs"]} for m, model in models.items()}
    first, *others = list(models)
    out = {}
    for m in others:
        runs = [k for k in by_run[first] if k in by_run[m]]
        out[m] = {key: paired_difference([by_run[first][k].get(key, math.nan) for k in runs],
                                         [by_run[m][k].get(key, math.nan) for k in runs]) for key in PAIRED}
    return out


def _paired_section(models: dict, labels: list) -> list:
    if len(labels) < 2:
        return []
    rows = {key: (label, unit, spec) for key, label, unit, spec in ROWS}
    md = ["", f"## Paired against `{labels[0]}` (the same runs; lower is better)", "",
          "Each run's value minus the first model's in the same preset x style x seed, the mean and its "
          "95 % bootstrap interval: a difference whose interval holds 0 is within the run-to-run spread.", "",
          "| model | metric | unit | its mean | minus the first's | 95 % interval | runs lower / higher | verdict |",
          "|---|---|---|---:|---:|---:|---:|---|"]
    for m in labels[1:]:
        for key, d in models[m]["paired"].items():
            label, unit, spec = rows.get(key, (key, "", ".3g"))
            verdict = _verdict_word(d).replace("tie", "tie (within the spread)")
            md.append(f"| {m} | {label} | {unit} | {_fmt(models[m]['summary'].get(key), spec)} | "
                      f"{_fmt(d['mean'], '+' + spec)} | {_fmt(d['low'], '+' + spec)} .. {_fmt(d['high'], '+' + spec)} | "
                      f"{d['lower']} / {d['higher']} | {verdict} |")
    return md


def _json_number(value):
    return float(value) if hasattr(value, "__float__") else str(value)


def _nanmean(values) -> float:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return sum(finite) / len(finite) if finite else float("nan")


def _plots(out: Path, models: dict) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from addon.core.evaluation.harness import NO_STYLE

    paths = []
    labels = list(models)
    # Control following: commanded and realised speed of each preset without style.
    base = [r for r in models[labels[0]]["runs"] if r.style == NO_STYLE.name]
    fig, axes = plt.subplots(len(base), 1, figsize=(10, 1.8 * len(base) + 0.5), squeeze=False)
    for ax, run in zip(axes[:, 0], base):
        t = np.arange(len(run.commanded_velocity)) / run.motion.fps
        ax.plot(t, np.linalg.norm(run.commanded_velocity, axis=-1), color="black", lw=1, label="commanded")
        for m in labels:
            same = next(r for r in models[m]["runs"] if r.style == NO_STYLE.name and r.preset == run.preset)
            ax.plot(t, np.linalg.norm(same.realised_velocity, axis=-1), lw=1, label=m)
        ax.set_ylabel("m/s")
        ax.set_title(f"{run.preset}: speed, no style", fontsize=9, loc="left")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("seconds")
    fig.tight_layout()
    paths.append(_save(fig, out / "control.png", plt))
    # The headline numbers per model, beside the held-out mocap.
    keys = ("skating_ratio", "jerk_peak_ratio", "contact_gap_cm", "ball_in_leg_pct", "reversals_per_min",
            "plausibility", "velocity_rmse_m_s", "t90_s")
    fig, axes = plt.subplots(2, 4, figsize=(12, 5))
    mocap = models[labels[0]]["mocap"].measures
    for ax, key in zip(axes.ravel(), keys):
        names = ["mocap"] + labels
        values = [mocap.get(key, float("nan"))] + [models[m]["summary"].get(key, float("nan")) for m in labels]
        ax.bar(range(len(names)), np.nan_to_num(values), color=["0.6"] + [f"C{i}" for i in range(len(labels))])
        ax.set_xticks(range(len(names)), names, rotation=30, fontsize=7)
        ax.set_title(key, fontsize=9)
    fig.tight_layout()
    paths.append(_save(fig, out / "quality.png", plt))
    # Styles: velocity RMSE per style and preset of the first model.
    groups = models[labels[0]]["groups"]
    styles = sorted({s for _, s in groups})
    presets = sorted({p for p, _ in groups})
    fig, ax = plt.subplots(figsize=(10, 3.5))
    width = 0.8 / max(len(styles), 1)
    for i, style in enumerate(styles):
        ax.bar(np.arange(len(presets)) + i * width, [groups.get((p, style), {}).get("velocity_rmse_m_s", 0.0)
                                                     for p in presets], width, label=style)
    ax.set_xticks(np.arange(len(presets)) + 0.4 - width / 2, presets)
    ax.set_ylabel("velocity RMSE (m/s)")
    ax.set_title(f"{labels[0]}: control following by style", fontsize=9, loc="left")
    ax.legend(fontsize=7, ncol=len(styles))
    fig.tight_layout()
    paths.append(_save(fig, out / "styles.png", plt))
    return paths


def _save(fig, path: Path, plt) -> Path:
    from addon.core.atomic import write_atomic_path

    write_atomic_path(path, lambda tmp: fig.savefig(tmp, dpi=80, format="png"))
    plt.close(fig)
    return path


def _contact_sheets(out: Path, models: dict) -> None:
    """A Workbench contact sheet of each preset (no style) per model, through the add-on's preview."""
    from ..blender_session import ensure_registered, quiet

    with quiet():
        import bpy

        ensure_registered()
    from addon.blender.data import convert
    from addon.blender.jobs import preview
    from addon.blender.jobs.bake import bake_take
    from addon.core.evaluation.harness import NO_STYLE
    from addon.core.names import file_in

    for label, model in models.items():
        for run in (r for r in model["runs"] if r.style == NO_STYLE.name):
            take = run.take
            with quiet():
                bpy.ops.wm.read_factory_settings(use_empty=True)
            scene = bpy.context.scene
            scene.render.fps, scene.render.fps_base = int(round(take.fps)), 1.0
            armature = convert.new_armature(bpy.context, take.skeleton, "Player")
            bake_take(scene, armature, take)
            scene.frame_start, scene.frame_end = 1, take.frames
            step = max(take.frames // SHEET_CELLS, 1)
            frames = list(range(0, take.frames, step))[:SHEET_CELLS]
            path = file_in(out, f"sheet_{label}_{run.preset}", ".png", fallback="sheet")
            with quiet():
                preview.render_contact_sheet(scene, armature, path, frames, fps=take.fps, labels=take.labels)
