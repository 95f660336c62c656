"""Actions and F-curves: the one place that knows layered Actions (4.4-4.5 and 5.0) and the 4.2-4.3 API.

Keys are written with `foreach_set` (one call per F-curve and attribute), never one key at a
time: a 40 s clip at 120 fps has over 600,000 keys. `channelbag` finds (or makes) where an
object's F-curves live in an Action.

Analysis signals (contacts, phase vectors) are F-curves on custom properties of the armature
(`courtside_*`), in the clip's own Action, in the slot the armature plays, so they switch with the
clip like the pose does, and the Graph Editor draws them next to the bones. The properties must
exist on the object (with UI data) for the curves to evaluate and for drivers to find them.
"""
from __future__ import annotations

import bpy
import numpy as np

from ...core.contacts import CONTACT_BONES

_INTERPOLATION = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items
LINEAR, CONSTANT = _INTERPOLATION["LINEAR"].value, _INTERPOLATION["CONSTANT"].value
PREFIX = "courtside_"  # the custom properties (and their F-curves) that Courtside writes
SIGNAL_GROUP = "Courtside"


def is_layered(action) -> bool:
    """Layered Actions (slots, layers, channelbags) exist from Blender 4.4 and are the only API in 5.0."""
    return hasattr(action, "layers") and hasattr(action, "slots")


def new_action(name: str, id_type: str = 'OBJECT'):
    """A new Action with one slot for `id_type` and one keyframe strip: (action, channel container).

    The container has `.fcurves` (a channelbag in 4.4+, the Action itself before).
    """
    action = bpy.data.actions.new(name)
    if not is_layered(action):
        return action, action
    # One slot name for every clip, so switching Actions on a character keeps slot auto-assignment.
    slot = action.slots.new(id_type, "Slot")
    layer = action.layers.new("Layer")
    strip = layer.strips.new(type='KEYFRAME')
    return action, strip.channelbag(slot, ensure=True)


def new_fcurve(container, data_path: str, index: int, group: str):
    if isinstance(container, bpy.types.Action):  # the 4.2-4.3 API: F-curves on the Action itself
        return container.fcurves.new(data_path, index=index, action_group=group)
    if "group_name" in container.fcurves.bl_rna.functions["new"].parameters:  # 5.0
        return container.fcurves.new(data_path, index=index, group_name=group)
    # 4.4-4.5: channelbag F-curves are made without a group; the group is set afterwards.
    fcurve = container.fcurves.new(data_path, index=index)
    fcurve.group = container.groups.get(group) or container.groups.new(group)
    return fcurve


def write_keys(fcurve, frames: np.ndarray, values: np.ndarray) -> None:
    """Linear keys at `frames` with `values`, both (n,), in three foreach_set calls."""
    n = len(frames)
    points = fcurve.keyframe_points
    points.add(n)
    co = np.empty((n, 2), dtype=np.float32)
    co[:, 0] = frames
    co[:, 1] = values
    flat = co.ravel()
    points.foreach_set("co", flat)
    # Handles on the keys, so the curve draws right and stays valid if made Bezier later.
    points.foreach_set("handle_left", flat)
    points.foreach_set("handle_right", flat)
    points.foreach_set("interpolation", np.full(n, LINEAR, dtype=np.int32))


def write_channels(container, channels, frames: np.ndarray) -> None:
    """channels: iterable of (data_path, group, values (n, k)); one F-curve per column."""
    for data_path, group, values in channels:
        for index in range(values.shape[1]):
            write_keys(new_fcurve(container, data_path, index, group), frames, values[:, index])


def action_slot_for(action, id_type: str = 'OBJECT'):
    """The slot an object uses in `action` (None before layered Actions)."""
    if not is_layered(action):
        return None
    for slot in action.slots:
        if slot.target_id_type in (id_type, 'UNSPECIFIED'):
            return slot
    return None


def assign_action(obj, action) -> None:
    """Make `action` the object's active Action; from 4.4 the slot must be chosen as well."""
    anim_data = obj.animation_data or obj.animation_data_create()
    anim_data.action = action
    if hasattr(anim_data, "action_slot"):
        slot = action_slot_for(action, obj.id_type)
        if slot is not None:
            anim_data.action_slot = slot


def channelbag(action, create: bool = False):
    """Where the object slot's F-curves of `action` live: its channelbag (4.4+), the Action itself
    before; with `create`, the slot, layer and strip are made when missing, else None then."""
    if not is_layered(action):
        return action
    slot = action_slot_for(action)
    if slot is None:
        if not create:
            return None
        slot = action.slots.new('OBJECT', "Slot")
    if not action.layers:
        if not create:
            return None
        action.layers.new("Layer")
    layer = action.layers[0]
    if not layer.strips:
        if not create:
            return None
        layer.strips.new(type='KEYFRAME')
    return layer.strips[0].channelbag(slot, ensure=create)


def write_step_keys(fcurve, frames: np.ndarray, values: np.ndarray) -> None:
    """Keys held until the next one (CONSTANT): for on/off signals, no ramp between frames."""
    write_keys(fcurve, frames, values)
    fcurve.keyframe_points.foreach_set("interpolation", np.full(len(frames), CONSTANT, dtype=np.int32))
    fcurve.update()


# -- analysis signals on custom properties ---------------------------------------------------------------

def contact_property(bone: str) -> str:
    return f"{PREFIX}contact_{bone}"


def phase_properties(bone: str) -> tuple[str, str]:
    return f"{PREFIX}phase_{bone}_sin", f"{PREFIX}phase_{bone}_cos"


def property_path(prop: str) -> str:
    return f'["{prop}"]'


def property_curves(action) -> dict:
    """{property name: F-curve} of the Courtside custom-property curves in `action`."""
    curves = {}
    for fcurve in channelbag(action, create=True).fcurves:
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


def _replace_curve(container, prop: str, frames: np.ndarray, values: np.ndarray, constant: bool) -> None:
    path = property_path(prop)
    old = container.fcurves.find(path, index=0)
    if old is not None:
        container.fcurves.remove(old)
    fcurve = new_fcurve(container, path, 0, SIGNAL_GROUP)
    if constant:
        write_step_keys(fcurve, frames, values)
    else:
        write_keys(fcurve, frames, values)


def bake_contacts(obj, action, contacts: np.ndarray) -> None:
    """contacts: (F, 5) bool in CONTACT_BONES order, keyed 0/1 at Blender frames 1..F."""
    container = channelbag(action, create=True)
    frames = np.arange(1, len(contacts) + 1, dtype=np.float32)
    for k, bone in enumerate(CONTACT_BONES):
        prop = contact_property(bone)
        ensure_property(obj, prop, f"Courtside: {bone.replace('_', ' ')} in contact (1) or not (0)", (0.0, 1.0))
        _replace_curve(container, prop, frames, contacts[:, k].astype(np.float32), constant=True)
    _tag_changed(obj, action)


def bake_phases(obj, action, vectors: np.ndarray) -> None:
    """vectors: (F, 5, 2) phase vectors amplitude * (sin, cos) of 2 pi phase (PhaseResult.vectors)."""
    container = channelbag(action, create=True)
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
