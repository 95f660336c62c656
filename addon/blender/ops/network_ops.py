"""Loading a network: `courtside.load_network` and `courtside.load_default_network` (`data.network` loads)."""
from __future__ import annotations

import bpy

from ...core.bundle import Bundle
from ...core.errors import CourtsideError
from ..data.network import default_network_path, load_into_scene
from .reporting import reports_errors


def _report_loaded(operator, bundle: Bundle) -> None:
    operator.report({'INFO'}, f"Loaded network {bundle.path.name}: {bundle.experts} experts, "
                              f"{bundle.layout.input_size} inputs, {bundle.layout.output_size} outputs")


class COURTSIDE_OT_load_network(bpy.types.Operator):
    """Load a trained Courtside network (a .npz model bundle) for this scene's character"""

    bl_idname = "courtside.load_network"
    bl_label = "Load Network"
    bl_options = {'REGISTER', 'UNDO'}

    filepath: bpy.props.StringProperty(subtype='FILE_PATH', options={'SKIP_SAVE'})
    filter_glob: bpy.props.StringProperty(default="*.npz", options={'HIDDEN'})

    @classmethod
    def poll(cls, context):
        return context.scene is not None and hasattr(context.scene, "courtside")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    @reports_errors
    def execute(self, context):
        if not self.filepath:
            raise CourtsideError("no model bundle chosen")
        _report_loaded(self, load_into_scene(context, self.filepath))
        return {'FINISHED'}


class COURTSIDE_OT_load_default_network(bpy.types.Operator):
    """Load the network that ships with Courtside (trained on the CMU basketball clips)"""

    bl_idname = "courtside.load_default_network"
    bl_label = "Load Default Network"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        if context.scene is None or not hasattr(context.scene, "courtside"):
            return False
        if default_network_path() is None:
            cls.poll_message_set("No default network is installed (presets/models/default.npz)")
            return False
        return True

    @reports_errors
    def execute(self, context):
        path = default_network_path()
        if path is None:
            raise CourtsideError("no default network is installed (presets/models/default.npz)")
        _report_loaded(self, load_into_scene(context, path, is_default=True))
        return {'FINISHED'}


classes = (COURTSIDE_OT_load_network, COURTSIDE_OT_load_default_network)
