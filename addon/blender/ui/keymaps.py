"""Number keys 1-5 set stand / move / dribble / hold / shoot in the Dope Sheet and Timeline."""
from __future__ import annotations

import bpy

from ...core.labels import LABELS
from ..ops.label_ops import COURTSIDE_OT_label_set

NUMBER_KEYS = ("ONE", "TWO", "THREE", "FOUR", "FIVE")  # stand, move, dribble, hold, shoot
KEYMAP = ("Dopesheet", 'DOPESHEET_EDITOR')  # the Dope Sheet editor, the Timeline included

_keymap_items: list = []


def register_keymaps() -> None:
    """Number keys 1-5 set stand / move / dribble / hold / shoot in the Dope Sheet and Timeline.

    The add-on key configuration does not exist in background mode (`blender -b`): no keys then.
    """
    keyconfig = bpy.context.window_manager.keyconfigs.addon
    if keyconfig is None:
        return
    keymap = keyconfig.keymaps.new(name=KEYMAP[0], space_type=KEYMAP[1])
    for key, label in zip(NUMBER_KEYS, LABELS):
        item = keymap.keymap_items.new(COURTSIDE_OT_label_set.bl_idname, key, 'PRESS')
        item.properties.label = label
        _keymap_items.append((keymap, item))


def unregister_keymaps() -> None:
    for keymap, item in _keymap_items:
        try:
            keymap.keymap_items.remove(item)
        except (ReferenceError, RuntimeError):  # the key configuration went first (Blender quitting)
            pass
    _keymap_items.clear()
