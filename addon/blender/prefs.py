"""Add-on preferences: where sidecars go, which Python trains. Read through `get_prefs`, which never fails."""
from __future__ import annotations

import sys
from types import SimpleNamespace

import bpy

# "addon" when registered from the source tree, "bl_ext.user_default.courtside" when installed.
ADDON_ID = __package__.rpartition(".")[0]

DEFAULTS = SimpleNamespace(sidecar_folder="", trainer_python="", user_presets_folder="")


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


def get_prefs(context=None):
    """The add-on's preferences, or the defaults when it is registered without being enabled
    in the preferences (from the source tree, in tests and on the command line)."""
    context = context or bpy.context
    addons = getattr(getattr(context, "preferences", None), "addons", None)
    entry = addons.get(ADDON_ID) if addons is not None else None
    prefs = getattr(entry, "preferences", None)
    return prefs if prefs is not None else DEFAULTS


def sidecar_folder(context=None) -> str | None:
    """The configured sidecar folder as an absolute path, or None for "next to the mocap"."""
    folder = get_prefs(context).sidecar_folder
    return bpy.path.abspath(folder) if folder else None


def trainer_python(context=None) -> str:
    """The Python that runs the trainer: the preference as an absolute path, else this interpreter."""
    path = getattr(get_prefs(context), "trainer_python", "")
    return bpy.path.abspath(path) if path else sys.executable


classes = (COURTSIDE_AddonPreferences,)
