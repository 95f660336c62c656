"""The Blender side of Courtside: the only package that imports bpy.

Four layers, each importing only the ones below it: `ui` (property groups, panels, lists,
preferences) -> `ops` (operators, one error-reporting path) -> `jobs` (import, analysis, live and
training sessions, bake, preview: no operators, no UI) -> `data` (Actions and channelbags, the
armature sampler, ball objects, the clip library, baked takes) -> `core`.

Each registering module lists its classes in `classes`; they register in this order (property groups
before what points at them, parent panels before their children, panels in sidebar order) and
unregister in reverse.
"""
from __future__ import annotations

import bpy

from .ops import (analysis_ops, bake_ops, contact_ops, export_ops, import_ops, label_ops, live_ops, network_ops,
                  retarget_ops, rig_ops, train_ops)
from .ui import (analysis_panels, bake_panel, keymaps, live_panel, live_props, network_panels, panels, preferences,
                 props, retarget_panel, retarget_props)

_MODULES = (preferences, props, live_props, retarget_props, import_ops, analysis_ops, label_ops, contact_ops,
            network_ops, train_ops, rig_ops, live_ops, bake_ops, export_ops, retarget_ops, panels, analysis_panels,
            network_panels, live_panel, bake_panel, retarget_panel)


def _classes():
    return [cls for module in _MODULES for cls in module.classes]


def register():
    for cls in _classes():
        bpy.utils.register_class(cls)
    props.register_properties()
    live_props.register_properties()
    retarget_props.register_properties()
    bpy.types.TOPBAR_MT_file_import.append(panels.menu_import)
    keymaps.register_keymaps()


def unregister():
    train_ops.stop_training()
    live_ops.stop_live()
    keymaps.unregister_keymaps()
    bpy.types.TOPBAR_MT_file_import.remove(panels.menu_import)
    retarget_props.unregister_properties()
    live_props.unregister_properties()
    props.unregister_properties()
    for cls in reversed(_classes()):
        bpy.utils.unregister_class(cls)
