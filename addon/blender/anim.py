"""Actions and F-curves written in bulk: layered Actions (4.4-4.5 and 5.0) and the 4.2-4.3 API.

Keys are written with `foreach_set` (one call per F-curve and attribute), never one key at a
time: a 40 s clip at 120 fps has over 600,000 keys.
"""
from __future__ import annotations

import bpy
import numpy as np

_LINEAR = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value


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
    points.foreach_set("interpolation", np.full(n, _LINEAR, dtype=np.int32))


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
