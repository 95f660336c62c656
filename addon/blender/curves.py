"""Analysis signals (contacts, phase vectors) as F-curves on custom properties of the armature.

The curves go into the clip's own Action, in the slot the armature plays, so they switch with the
clip like the pose does, and the Graph Editor draws them next to the bones. The properties must
exist on the object (with UI data) for the curves to evaluate and for drivers to find them.
"""
from __future__ import annotations

import bpy
import numpy as np

from ..core.contacts import CONTACT_BONES
from . import anim

PREFIX = "courtside_"
GROUP = "Courtside"
_CONSTANT = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["CONSTANT"].value


def contact_property(bone: str) -> str:
    return f"{PREFIX}contact_{bone}"


def phase_properties(bone: str) -> tuple[str, str]:
    return f"{PREFIX}phase_{bone}_sin", f"{PREFIX}phase_{bone}_cos"


def data_path(prop: str) -> str:
    return f'["{prop}"]'


def clip_channels(action):
    """Where the armature's F-curves of `action` live: its object slot's channelbag (4.4+), else the Action."""
    if not anim.is_layered(action):
        return action
    slot = anim.action_slot_for(action) or action.slots.new('OBJECT', "Slot")
    if not action.layers:
        action.layers.new("Layer")
    layer = action.layers[0]
    strip = layer.strips[0] if layer.strips else layer.strips.new(type='KEYFRAME')
    return strip.channelbag(slot, ensure=True)


def property_curves(action) -> dict:
    """{property name: F-curve} of the Courtside custom-property curves in `action`."""
    curves = {}
    for fcurve in clip_channels(action).fcurves:
        path = fcurve.data_path
        if path.startswith(f'["{PREFIX}') and path.endswith('"]'):
            curves[path[2:-2]] = fcurve
    return curves


def ensure_property(obj, prop: str, description: str, limits: tuple[float, float] | None = None) -> None:
    if prop not in obj.keys():
        obj[prop] = 0.0
    ui = obj.id_properties_ui(prop)
    if limits is None:
        ui.update(description=description)
    else:
        ui.update(description=description, min=limits[0], max=limits[1], soft_min=limits[0], soft_max=limits[1])


def write_step_keys(fcurve, frames: np.ndarray, values: np.ndarray) -> None:
    """Keys held until the next one (CONSTANT): for on/off signals, no ramp between frames."""
    anim.write_keys(fcurve, frames, values)
    fcurve.keyframe_points.foreach_set("interpolation", np.full(len(frames), _CONSTANT, dtype=np.int32))
    fcurve.update()


def _replace_curve(container, prop: str, frames: np.ndarray, values: np.ndarray, constant: bool) -> None:
    path = data_path(prop)
    old = container.fcurves.find(path, index=0)
    if old is not None:
        container.fcurves.remove(old)
    fcurve = anim.new_fcurve(container, path, 0, GROUP)
    if constant:
        write_step_keys(fcurve, frames, values)
    else:
        anim.write_keys(fcurve, frames, values)


def bake_contacts(obj, action, contacts: np.ndarray) -> None:
    """contacts: (F, 5) bool in CONTACT_BONES order, keyed 0/1 at Blender frames 1..F."""
    container = clip_channels(action)
    frames = np.arange(1, len(contacts) + 1, dtype=np.float32)
    for k, bone in enumerate(CONTACT_BONES):
        prop = contact_property(bone)
        ensure_property(obj, prop, f"Courtside: {bone.replace('_', ' ')} in contact (1) or not (0)", (0.0, 1.0))
        _replace_curve(container, prop, frames, contacts[:, k].astype(np.float32), constant=True)
    _tag_changed(obj, action)


def bake_phases(obj, action, vectors: np.ndarray) -> None:
    """vectors: (F, 5, 2) phase vectors amplitude * (sin, cos) of 2 pi phase (PhaseResult.vectors)."""
    container = clip_channels(action)
    frames = np.arange(1, len(vectors) + 1, dtype=np.float32)
    for k, bone in enumerate(CONTACT_BONES):
        for prop, column, kind in zip(phase_properties(bone), (0, 1), ("sin", "cos")):
            ensure_property(obj, prop, f"Courtside: local phase of the {bone.replace('_', ' ')}, "
                                       f"amplitude * {kind}(2 pi phase)")
            _replace_curve(container, prop, frames, vectors[:, k, column].astype(np.float32), constant=False)
    _tag_changed(obj, action)


def _tag_changed(obj, action) -> None:
    """New ID properties and F-curves do not tag anything by themselves: without this the evaluated
    object lacks the properties until something else updates it, and the curves do not play."""
    obj.update_tag()
    action.update_tag()
