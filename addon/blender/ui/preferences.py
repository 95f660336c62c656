"""Add-on preferences: where sidecars go, which Python trains, where user presets live (read through
`data.prefs`)."""
from __future__ import annotations

import bpy

from ..data.prefs import ADDON_ID, DEFAULTS


class COURTSIDE_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_ID

    sidecar_folder: bpy.props.StringProperty(
        name="Sidecar Folder",
        description="Folder for clip sidecar files (.courtside.json); empty: next to each mocap file",
        subtype='DIR_PATH',
        default=DEFAULTS.sidecar_folder,
    )
    trainer_python: bpy.props.StringProperty(
        name="Trainer Python",
        description="A Python executable with PyTorch (e.g. a virtual environment's python) that runs the "
                    "trainer; empty: Blender's own Python, which usually has no PyTorch",
        subtype='FILE_PATH',
        default=DEFAULTS.trainer_python,
    )

    user_presets_folder: bpy.props.StringProperty(
        name="User Presets Folder",
        description="Folder for user style presets when Courtside is not installed as an extension "
                    "(installed: the extension's user folder); empty: a temporary folder",
        subtype='DIR_PATH',
        default=DEFAULTS.user_presets_folder,
    )

    def draw(self, context):
        self.layout.prop(self, "sidecar_folder")
        self.layout.prop(self, "trainer_python")
        self.layout.prop(self, "user_presets_folder")


classes = (COURTSIDE_AddonPreferences,)
