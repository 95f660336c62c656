"""`courtside demo`: the whole product once, headless, on the shipped defaults.

The shipped network (`presets/models/default.npz`) plays the shipped control performance
`presets/controls/showcase.json` (14 s: dribbling on the spot and forward, two crossovers, a
turn, a stop, a shot) in a shipped style; the motion is baked to an Action on an armature in
Blender (NLA strip, ball object, contact / phase / label curves) and written out as
  <name>.blend               the scene with the baked character and ball
  <name>.usda                UsdSkel with the mannequin bound to the skeleton (read back, skinned by
                             USD and validated before the command ends)
  <name>.exr                 the bone animation texture
  <name>_contact_sheet.png   Workbench renders of the motion in a grid
into the output folder, which is printed. Every file is written to a temporary name and renamed.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from ..blender_session import ensure_registered, quiet, report_text, save_blend
from .synthesize import DEFAULT_MODEL

NAME = "demo"
HELP = "Synthesise the shipped showcase with the default network, bake it and write .blend, .usda, .exr and a PNG"
DEFAULT_OUT = Path("courtside_demo")
SHEET_CELLS = 12


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help=f"output folder (default ./{DEFAULT_OUT}, whose files each run replaces)")
    parser.add_argument("--controls", default="showcase", metavar="PRESET", help="control preset (default showcase)")
    parser.add_argument("--style", default="subtle", metavar="NAME", help="style preset (default subtle)")
    parser.add_argument("--model", default=str(DEFAULT_MODEL), metavar="BUNDLE", help="model bundle (.npz)")
    parser.add_argument("--seconds", type=float, help="length (default: the preset's duration)")
    parser.add_argument("--up-axis", choices=("Z", "Y"), default="Z", help="the USD file's up axis")
    parser.add_argument("--overwrite", action="store_true", help="replace existing files in --out")
    parser.add_argument("--no-render", action="store_true", help="skip the contact sheet")


def _fail(message: str) -> int:
    print(f"courtside demo: {message}", file=sys.stderr)
    return 1


def run(args: argparse.Namespace) -> int:
    from addon.core.bundle import load_bundle
    from addon.core.control_curves import load_control_preset
    from addon.core.errors import CourtsideError
    from addon.core.names import file_in
    from addon.core.styles import get_style

    out = args.out or DEFAULT_OUT
    overwrite = args.overwrite or args.out is None  # the default folder is the demo's own
    try:
        curves = load_control_preset(args.controls)
        style = get_style(args.style)
        seconds = args.seconds if args.seconds is not None else curves.duration
        if not 0 < seconds <= 600:
            return _fail("--seconds must be in (0, 600]")
        out.mkdir(parents=True, exist_ok=True)
        # The preset's name is data: one safe file name, checked to stay inside --out.
        paths = {kind: file_in(out, curves.name, suffix, fallback="demo") for kind, suffix in (
            ("blend", ".blend"), ("usd", ".usda"), ("exr", ".exr"), ("sheet", "_contact_sheet.png"))}
        if args.no_render:
            del paths["sheet"]
        existing = [p for p in paths.values() if p.exists()]
        if existing and not overwrite:
            raise CourtsideError("exists; pass --overwrite to replace it", existing[0])
        bundle = load_bundle(args.model)
        return _demo(args, bundle, curves, style, seconds, paths)
    except CourtsideError as exc:
        return _fail(str(exc))
    except OSError as exc:
        return _fail(f"{exc.filename or out}: {exc.strerror or exc}")


def machine_load() -> str:
    """' (machine busy: load 3.1 on 2 cores)': the 1-minute load average beside a speed figure, since
    other work on the machine slows the demo several times; '' where there is no load average."""
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):  # Windows
        return ""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    state = "busy" if load >= 0.5 * cores else "mostly idle"
    return f" (machine {state}: load {load:.1f} on {cores} core{'s' if cores != 1 else ''})"


def _demo(args, bundle, curves, style, seconds: float, paths: dict) -> int:
    import numpy as np

    from addon.core.mannequin import build_mannequin
    from addon.core.skinning import linear_blend_skinning
    from addon.core.synthesis import synthesize
    from addon.exporters.exr_texture import write_bone_texture
    from addon.exporters.usd_mesh import read_usd_skinned_points
    from addon.exporters.usd_skel import read_usd_world_positions, validate_usd, write_usd

    timings = {}
    load = machine_load()  # before our own work adds to it
    started = time.perf_counter()
    synthesis = synthesize(bundle, curves, seconds, style, name=curves.name)
    take = synthesis.take
    timings["synthesis"] = time.perf_counter() - started

    with quiet():
        import bpy

        ensure_registered()
        bpy.ops.wm.read_factory_settings(use_empty=True)
    from addon.blender.data import convert
    from addon.blender.jobs import preview
    from addon.blender.jobs.bake import bake_take

    context = bpy.context
    scene = context.scene
    scene.render.fps, scene.render.fps_base = int(round(take.fps)), 1.0
    started = time.perf_counter()
    armature = convert.new_armature(context, take.skeleton, "Player")
    baked = bake_take(scene, armature, take)
    timings["bake"] = time.perf_counter() - started
    scene.frame_start, scene.frame_end = 1, take.frames

    started = time.perf_counter()
    body = build_mannequin(take.skeleton, name="Mannequin")
    write_usd(paths["usd"], [take], up_axis=args.up_axis, overwrite=True, mesh=body)
    readback = next(iter(read_usd_world_positions(paths["usd"]).values()))
    rotations, positions = take.world()
    usd_error_mm = float(abs(readback - positions).max() * 1e3)
    rest_rotations = np.tile([1.0, 0.0, 0.0, 0.0], (len(take.skeleton), 1))  # Courtside rests are unrotated
    skinned = linear_blend_skinning(body, rest_rotations, take.skeleton.rest_positions(), rotations, positions)
    body_error_mm = float(abs(read_usd_skinned_points(paths["usd"]) - skinned).max() * 1e3)
    usd_errors = validate_usd(paths["usd"])
    timings["usd"] = time.perf_counter() - started

    started = time.perf_counter()
    write_bone_texture(paths["exr"], take, overwrite=True)
    timings["exr"] = time.perf_counter() - started

    if "sheet" in paths:
        started = time.perf_counter()
        step = max(take.frames // SHEET_CELLS, 1)
        frames = list(range(0, take.frames, step))[:SHEET_CELLS]
        with quiet():
            preview.render_contact_sheet(scene, armature, paths["sheet"], frames, fps=take.fps, labels=take.labels)
        timings["render"] = time.perf_counter() - started

    started = time.perf_counter()
    try:
        save_blend(paths["blend"])
    except (OSError, RuntimeError) as error:
        return _fail(f"{paths['blend']}: cannot save ({report_text(error)})")
    timings["blend"] = time.perf_counter() - started

    realtime = take.duration / (timings["synthesis"] + timings["bake"])
    print(f"courtside demo: {take.name}, {take.frames} frames ({take.duration:.1f} s at {take.fps:g} fps), "
          f"style {style.name} (seed {style.seed}, amplitude {style.amplitude:g})")
    print(f"  synthesis {timings['synthesis']:.2f} s + bake {timings['bake']:.2f} s: {realtime:.0f}x faster than "
          f"real time{load}; {baked.keys:,} keys on '{baked.action.name}'")
    print(f"  USD read back within {usd_error_mm:.4f} mm, {len(usd_errors)} validation errors; mannequin "
          f"({len(body.points):,} points) skinned by USD within {body_error_mm:.4f} mm of numpy skinning")
    for message in usd_errors[:5]:
        print(f"    {message}")
    for kind, path in paths.items():
        print(f"  {path}  ({path.stat().st_size / 1024:,.0f} KiB)")
    print(f"output folder: {paths['blend'].parent.resolve()}")
    return 1 if usd_errors else 0
