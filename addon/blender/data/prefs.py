"""The add-on's preferences read back (`get_prefs` never fails) and the folders Courtside writes to.

The preferences themselves (`ui.preferences.COURTSIDE_AddonPreferences`) are UI; what they choose
(sidecar folder, trainer Python, user presets) is read here, below every layer that needs it.
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path
from types import SimpleNamespace

import bpy

# "addon" when registered from the source tree, "bl_ext.user_default.courtside" when installed
# (this module is <add-on>.blender.data.prefs).
ADDON_ID = __package__.rsplit(".", 2)[0]

DEFAULTS = SimpleNamespace(sidecar_folder="", trainer_python="", user_presets_folder="")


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


def user_styles_folder(create: bool = False) -> Path:
    """`<extension user folder>/styles` when installed as an extension, else the preferences' user
    presets folder, else `<temp>/courtside-styles` (from the source tree)."""
    base = ""
    try:
        base = bpy.utils.extension_path_user(ADDON_ID, path="styles", create=create)
    except (ValueError, AttributeError):  # "addon" from the source tree is no extension
        base = ""
    if not base:
        configured = getattr(get_prefs(), "user_presets_folder", "")
        base = str(Path(bpy.path.abspath(configured)) / "styles") if configured else \
            str(Path(tempfile.gettempdir()) / "courtside-styles")
    path = Path(base)
    if create:
        path.mkdir(parents=True, exist_ok=True)
    return path


def runs_root(create: bool = True) -> Path:
    """`<extension user folder>/runs`, or `<temp>/courtside-runs` when not installed as an extension."""
    try:
        base = bpy.utils.extension_path_user(ADDON_ID, path="runs", create=create)
    except ValueError:  # "addon" from the source tree is no extension
        base = ""
    return Path(base) if base else Path(tempfile.gettempdir()) / "courtside-runs"
