"""The Blender side of Courtside: the only package that imports bpy.

Each module lists its classes in `classes`; they register in this order and unregister in reverse.
"""
from __future__ import annotations

import bpy

from . import (analysis_ops, bake_ops, contacts_ui, control_rig, labels_ui, live_ops, live_ui, network_ui, ops_import,
               panels, prefs, props, train_ops, ui_list)

_MODULES = (prefs, props, ops_import, analysis_ops, ui_list, panels, labels_ui, contacts_ui, network_ui, train_ops,
            control_rig, live_ops, live_ui, bake_ops)


def _classes():
    return [cls for module in _MODULES for cls in module.classes]


def register():
    for cls in _classes():
        bpy.utils.register_class(cls)
    props.register_properties()
    live_ui.register_properties()
    bpy.types.TOPBAR_MT_file_import.append(ops_import.menu_import)
    labels_ui.register_keymaps()


def unregister():
    train_ops.stop_training()
    live_ops.stop_live()
    labels_ui.unregister_keymaps()
    bpy.types.TOPBAR_MT_file_import.remove(ops_import.menu_import)
    live_ui.unregister_properties()
    props.unregister_properties()
    for cls in reversed(_classes()):
        bpy.utils.unregister_class(cls)
