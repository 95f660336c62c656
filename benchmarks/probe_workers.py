"""What a probe worker does with one input, in process (see `probe_reliability.worker_main`).

`setup(kind)` returns `fn(case) -> problem or None`: None when the input was accepted with a
plausible result, a string naming what is wrong when a wrong result was accepted; a refused input
raises (a CourtsideError, or `OpError` with an operator's report). The Blender kinds register the
add-on from the source tree, like the `courtside` command.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from probe_reliability import OpError, strict_json


def clip_problem(clip) -> str | None:
    if not 1.0 <= clip.fps <= 10_000.0:
        return f"a clip at {clip.fps:g} fps accepted"
    for name in ("rotations", "translations"):
        if not np.isfinite(getattr(clip, name)).all():
            return f"non-finite {name} accepted"
    if clip.frames and np.abs(clip.translations).max() > 1e4:
        return f"translations up to {np.abs(clip.translations).max():.3g} m accepted"
    height = clip.height()
    if not np.isfinite(height) or not 0.05 < height < 10:
        return f"standing height {height:.3g} m accepted"
    return None


def _analysis_problem(analysis) -> str | None:
    ph = analysis.phases
    for name in ("frequency", "amplitude"):
        value = getattr(ph, name, None)
        if value is not None and not np.isfinite(value).all():
            return f"non-finite phase {name}"
    return None


def core_clip(case):
    from addon.core.analysis import analyze_clip, sidecar_with_analysis
    from addon.core.contacts import ContactSettings
    from addon.core.library import load_clip
    from addon.core.sidecar import read_sidecar, sidecar_path

    clip = load_clip(case["path"])
    problem = clip_problem(clip)
    if problem or not case.get("analyze"):
        return problem
    sidecar = read_sidecar(sidecar_path(case["path"])) or {}
    settings = ContactSettings.from_json((sidecar.get("contacts") or {}).get("settings"))
    analysis = analyze_clip(clip, sidecar, settings)
    problem = _analysis_problem(analysis)
    if problem:
        return problem
    try:
        json.dumps(sidecar_with_analysis(sidecar, analysis, settings), allow_nan=False)
    except ValueError:
        return "the sidecar it would write holds NaN or Infinity"
    return None


def core_bundle(case):
    from addon.core.bundle import load_bundle

    bundle = load_bundle(case["path"])
    if Path(case["marker"]).exists():
        return "SECURITY: a pickle in the bundle was executed"
    for name, value in bundle.weights.items():
        if value.dtype != np.float32 or not np.isfinite(value).all():
            return f"'{name}' handed out as {value.dtype} / non-finite"
    return None


def core_write(case):
    """Writers aimed at a full file system: must raise a CourtsideError naming the file."""
    from addon.core.atomic import write_text_atomic
    from addon.core.sidecar import write_sidecar

    target = Path(case["path"])
    if case["writer"] == "sidecar":
        write_sidecar(target, {"labels": {"segments": [{"label": "dribble", "start": 0, "end": 9}] * 20000}})
    elif case["writer"] == "text":
        write_text_atomic(target, "x" * 2_000_000)
    elif case["writer"] == "usd":
        from addon.core.library import load_clip
        from addon.core.take import Take
        from addon.exporters.usd_skel import write_usd

        clip = load_clip(case["clip"])
        write_usd(target, [Take(clip.name, clip.skeleton, clip.rotations, clip.translations, clip.fps)], overwrite=True)
    elif case["writer"] == "bundle":
        from addon.core.bundle import load_bundle, save_bundle

        bundle = load_bundle(case["bundle"])
        save_bundle(target, bundle.weights, bundle.metadata)
    return "wrote onto a full file system without an error"


# -- Blender ------------------------------------------------------------------------------------------

def _op(call, *args, **kwargs):
    try:
        result = call(*args, **kwargs)
    except RuntimeError as error:
        raise OpError(str(error)) from None
    if 'FINISHED' not in result:
        raise OpError(f"operator returned {sorted(result)} without an error report")
    return result


def _action_values(action) -> np.ndarray:
    curves = []
    if getattr(action, "layers", None):
        for layer in action.layers:
            for strip in layer.strips:
                for bag in getattr(strip, "channelbags", ()):
                    curves += list(bag.fcurves)
    else:
        curves = list(getattr(action, "fcurves", ()))
    out = []
    for fc in curves:
        co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
        fc.keyframe_points.foreach_get("co", co)
        out.append(co[1::2])
    return np.concatenate(out) if out else np.zeros(0)


def _scene_problem(bpy) -> str | None:
    scene = bpy.context.scene
    for entry in scene.courtside.clips:
        if not 1.0 <= entry.fps <= 10_000.0:
            return f"clip '{entry.name}' at {entry.fps:g} fps accepted"
    for obj in bpy.data.objects:
        if obj.type == 'ARMATURE':
            lengths = np.array([b.length for b in obj.data.bones])
            if not np.isfinite(lengths).all():
                return "non-finite bone lengths accepted"
        action = obj.animation_data.action if obj.animation_data else None
        if action is not None:
            values = _action_values(action)
            if values.size and not np.isfinite(values).all():
                return f"non-finite keys on '{action.name}' accepted"
            if values.size and np.abs(values).max() > 1e5:
                return f"keys up to {np.abs(values).max():.3g} on '{action.name}' accepted"
    return None


def _setup_bpy():
    import bpy

    from courtside.blender_session import ensure_registered, quiet

    with quiet():
        ensure_registered()
    return bpy, quiet


def bpy_kinds():
    bpy, quiet = _setup_bpy()

    def clean_scene():
        with quiet():
            bpy.ops.wm.read_factory_settings(use_empty=True)

    def import_analyze(case):
        clean_scene()
        path = Path(case["path"])
        _op(bpy.ops.courtside.import_clips, files=[{"name": str(path)}], directory="")
        problem = _scene_problem(bpy)
        if problem or not case.get("analyze"):
            return problem
        _op(bpy.ops.courtside.analyze_clip)
        side = path.with_name(path.stem + ".courtside.json")
        return _scene_problem(bpy) or (strict_json(side) if side.exists() else None)

    def network(case):
        clean_scene()
        _op(bpy.ops.courtside.load_default_network)
        record = bpy.context.scene.courtside.network
        before = (record.filepath, record.experts, record.inputs, record.is_default)
        try:
            _op(bpy.ops.courtside.load_network, filepath=case["path"])
        except Exception:
            if before != (record.filepath, record.experts, record.inputs, record.is_default):
                case["_lost_extra"] = ["the scene's network record (half-updated by the failed load)"]
            raise
        if Path(case["marker"]).exists():
            return "SECURITY: a pickle in the bundle was executed"
        return None

    def style(case):
        clean_scene()
        _op(bpy.ops.courtside.save_style_preset, name=case["name"], seed=2, amplitude=0.3, folder=case["out"])
        return None

    return {"bpy_import": import_analyze, "bpy_network": network, "bpy_style": style}


def setup(kind: str):
    if kind.startswith("bpy"):
        return bpy_kinds()[kind]
    return {"core_clip": core_clip, "core_bundle": core_bundle, "core_write": core_write}[kind]
