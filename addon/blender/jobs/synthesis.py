"""Offline synthesis from a Control Rig: its keyed channels sampled at the controller's rate into core
ControlCurves, run through `core.synthesis` for an armature's skeleton, placed under the armature."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ...core import control_curves
from ...core.errors import CourtsideError
from ...core.features import FPS as SYNTHESIS_FPS
from ...core.take import Take
from ..data import anim
from ..data.control_rig import RigSampler, scene_fps
from .live import network_skeleton


def rig_keyed_range(rig) -> tuple[float, float] | None:
    anim_data = rig.animation_data
    action = anim_data.action if anim_data is not None else None
    if action is None:
        return None
    ranges = [tuple(f.range()) for f in anim.channelbag(action, create=True).fcurves if len(f.keyframe_points)]
    if not ranges:
        return None
    return min(r[0] for r in ranges), max(r[1] for r in ranges)


def rig_control_curves(rig, scene, start_frame: float, seconds: float, name: str) -> control_curves.ControlCurves:
    """The rig's channels sampled every 1/30 s from `start_frame` (scene frames) as core ControlCurves."""
    fps = scene_fps(scene)
    count = max(int(round(seconds * SYNTHESIS_FPS)), 1)
    times = np.arange(count) / SYNTHESIS_FPS
    sampler = RigSampler(rig)
    rows = [sampler.values(start_frame + t * fps) for t in times]
    channels = {c: (times.copy(), np.array([r[c] for r in rows], dtype=np.float64))
                for c in control_curves.CHANNEL_NAMES}
    return control_curves.ControlCurves(name=name, duration=float(seconds), channels=channels,
                                        source=f"Control Rig '{rig.name}'")


def synthesize_from_rig(scene, armature, rig, bundle, style, *, seconds: float = 0.0, name: str = "",
                        progress=None) -> Take:
    """The synthesis of the rig's performance (`seconds`, 0: its keyed range) with `bundle` in `style` for
    `armature` (its skeleton, starting under its origin); the take is named `name`, else after the rig's
    control preset or the rig."""
    from ...core.synthesis import synthesize  # noqa: PLC0415

    keyed = rig_keyed_range(rig)
    if keyed is None:
        raise CourtsideError(f"Control Rig '{rig.name}' has no keys; key its channels or load a control preset")
    seconds = seconds or (keyed[1] - keyed[0]) / scene_fps(scene)
    if seconds <= 0:
        raise CourtsideError(f"Control Rig '{rig.name}' is keyed on one frame only; set the Seconds to synthesise")
    skeleton = network_skeleton(armature, bundle)
    name = name or str(rig.get("courtside_control_preset") or rig.name)
    curves = rig_control_curves(rig, scene, keyed[0], seconds, name)
    take = synthesize(bundle, curves, seconds, style, skeleton=skeleton, name=name, progress=progress).take
    return shifted_to(take, armature)


def shifted_to(take: Take, armature) -> Take:
    """The take moved on the floor to start under the armature's origin (as the live session places it)."""
    offset = np.array(armature.matrix_world.translation, dtype=np.float64)
    offset[2] = 0.0
    if not offset.any():
        return take
    roots = take.skeleton.parents < 0
    translations = take.translations.copy()
    translations[:, roots] += offset
    ball = take.ball + offset if take.ball is not None else None
    return replace(take, translations=translations, ball=ball)
