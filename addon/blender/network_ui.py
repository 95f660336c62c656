"""Loading a network: `courtside.load_network`, `courtside.load_default_network` and the Network panel.

`core.bundle.load_bundle` reads and checks the file (numpy only); the skeleton it was trained for
must be the active clip's armature's when there is one. What the scene shows and saves is on
`scene.courtside.network` (path, name, sizes, clips): it survives save and reload, and the bundle
itself is read again from that path when first needed (`active_bundle`). In memory, bundles are
cached by path (and the file's size and time, so a retrained bundle is read again).
"""
from __future__ import annotations

import os
from pathlib import Path

import bpy
import numpy as np

from ..core.bundle import Bundle, array_json, load_bundle
from ..core.errors import CourtsideError
from ..core.presets import shipped_folder
from . import clip_store
from .panels import SidebarPanel

DEFAULT_NETWORK = "default.npz"

_cache: dict[str, tuple[tuple, Bundle]] = {}  # real path -> ((size, mtime), bundle)


# -- where the default network is ----------------------------------------------------------------------

def default_network_candidates() -> list[Path]:
    """The shipped presets/models/default.npz (inside the extension folder, or the repository's)."""
    return [shipped_folder("models") / DEFAULT_NETWORK]


def default_network_path() -> Path | None:
    return next((path for path in default_network_candidates() if path.is_file()), None)


# -- loading -------------------------------------------------------------------------------------------

def _file_key(path: Path) -> tuple:
    stat = path.stat()
    return stat.st_size, stat.st_mtime_ns


def load_network(path, expect_skeleton=None) -> Bundle:
    """The bundle at `path` (cached); a CourtsideError for a missing, corrupt or foreign file."""
    path = Path(path)
    key = os.path.realpath(path)
    try:
        stamp = _file_key(path)
    except (OSError, ValueError):  # (ValueError: a path the system cannot name, e.g. with a NUL)
        _cache.pop(key, None)
        return load_bundle(path, expect_skeleton)  # raises the bundle's own "no such model bundle"
    cached = _cache.get(key)
    if cached is not None and cached[0] == stamp:
        bundle = cached[1]
        if expect_skeleton is None or tuple(expect_skeleton) == bundle.skeleton_names:
            return bundle
        return load_bundle(path, expect_skeleton)  # raises the bundle's own skeleton message
    bundle = load_bundle(path, expect_skeleton)
    _cache[key] = (stamp, bundle)
    return bundle


def clear_cache() -> None:
    _cache.clear()


def character_skeleton(context) -> list[str] | None:
    """The bone names of the active clip's armature (the character a network must fit), if any."""
    entry = clip_store.active_entry(context)
    armature = getattr(entry, "armature", None) if entry is not None else None
    if armature is None or armature.type != 'ARMATURE':
        return None
    return [bone.name for bone in armature.data.bones]


def bundle_clips(bundle: Bundle) -> list[str] | None:
    """The clips a bundle was trained on: from its metadata, else from its dataset file when it is still there."""
    dataset = bundle.metadata.get("dataset") or {}
    for key in ("clips", "sources"):
        items = dataset.get(key)
        if isinstance(items, list) and items:
            return [Path(i.get("file", "?") if isinstance(i, dict) else str(i)).stem for i in items]
    path = dataset.get("path")
    if not path:
        return None
    candidates = [Path(path)]
    if not candidates[0].is_absolute():
        candidates.append(bundle.path.parent / path)
    candidates.append(bundle.path.parent / "dataset.npz")  # the run folder's
    for candidate in candidates:
        try:
            with np.load(candidate, allow_pickle=False) as npz:  # reads only the small "meta" member
                if str(npz["hash"]) != dataset.get("hash"):
                    continue
                sources = array_json(npz["meta"]).get("sources") or []
            return [Path(s["file"]).stem for s in sources]
        except Exception:  # missing, moved, damaged: the clips are then unknown, nothing more
            continue
    return None


def network_fields(bundle: Bundle, *, is_default: bool = False, clips=None) -> dict:
    """What `scene.courtside.network` shows of a bundle, worked out in full before anything is set."""
    layout = bundle.layout
    meta = bundle.metadata
    sizes = (meta.get("network") or {}).get("hidden") or [w.shape[2] for w, _ in bundle.layers("motion")[:-1]]
    clips = list(clips) if clips is not None else bundle_clips(bundle)
    dataset = meta.get("dataset") or {}
    try:
        size_mb = bundle.path.stat().st_size / 2 ** 20
    except OSError:
        size_mb = 0.0
    return dict(
        filepath=str(bundle.path), name=bundle.path.name, is_default=is_default, experts=bundle.experts,
        hidden=" x ".join(str(s) for s in sizes), inputs=layout.input_size, outputs=layout.output_size,
        gating_inputs=layout.gating_size, bones=len(bundle.skeleton_names),
        clips=", ".join(clips) if clips else "", dataset_hash=str(dataset.get("hash") or ""),
        dataset_rows=int(dataset.get("rows") or 0), size_mb=size_mb, dtype=bundle.stored_dtype,
        has_control_model=bundle.has_control_model)


def store_network(network, bundle: Bundle, *, is_default: bool = False, clips=None) -> None:
    """Name the loaded network on the scene settings (`scene.courtside.network`): every field or,
    when one cannot be set, none (the previous network stays named whole)."""
    try:
        fields = network_fields(bundle, is_default=is_default, clips=clips)
    except (TypeError, ValueError, AttributeError) as exc:  # (a bundle made in memory, not by load_bundle)
        raise CourtsideError(f"the network's metadata cannot be shown on the scene ({exc})", bundle.path) from None
    before = {key: getattr(network, key) for key in fields}
    try:
        for key, value in fields.items():
            setattr(network, key, value)
    except (TypeError, ValueError, OverflowError) as exc:
        for key, value in before.items():
            setattr(network, key, value)
        raise CourtsideError(f"the network cannot be shown on the scene ({exc})", bundle.path) from None


def load_into_scene(context, path, *, is_default: bool = False, clips=None) -> Bundle:
    """Load and check `path` for the active character, then name it on the scene. On any error the
    scene's network is left as it was: the whole bundle is read and checked (`core.bundle`) before
    any field is set."""
    bundle = load_network(bpy.path.abspath(str(path)), expect_skeleton=character_skeleton(context))
    store_network(context.scene.courtside.network, bundle, is_default=is_default, clips=clips)
    return bundle


def network_path(scene) -> Path | None:
    network = scene.courtside.network
    if network.is_default:
        return default_network_path() or (Path(network.filepath) if network.filepath else None)
    return Path(bpy.path.abspath(network.filepath)) if network.filepath else None


def active_bundle(scene) -> Bundle | None:
    """The scene's network in memory (read from its path the first time, e.g. after opening a .blend);
    None when none is loaded. A CourtsideError when its file is gone or damaged."""
    path = network_path(scene)
    return None if path is None else load_network(path)


def is_in_memory(scene) -> bool:
    path = network_path(scene)
    return path is not None and os.path.realpath(path) in _cache


# -- operators -----------------------------------------------------------------------------------------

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

    def execute(self, context):
        if not self.filepath:
            self.report({'ERROR'}, "no model bundle chosen")
            return {'CANCELLED'}
        try:
            bundle = load_into_scene(context, self.filepath)
        except CourtsideError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        _report_loaded(self, bundle)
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

    def execute(self, context):
        path = default_network_path()
        if path is None:
            self.report({'ERROR'}, "no default network is installed (presets/models/default.npz)")
            return {'CANCELLED'}
        try:
            bundle = load_into_scene(context, path, is_default=True)
        except CourtsideError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        _report_loaded(self, bundle)
        return {'FINISHED'}


# -- the panel -----------------------------------------------------------------------------------------

def network_status(scene) -> tuple[str, str]:
    """(text, icon): the network live sessions and synthesis bakes of this scene use. One wording for
    the Network and the Live panels: with nothing loaded, the shipped default is used when needed."""
    network = scene.courtside.network
    if network.filepath or network.is_default:
        return (f"{network.name} (default)" if network.is_default else network.name), 'NETWORK_DRIVE'
    if default_network_path() is not None:
        return "Default network (shipped, loads when first used)", 'NETWORK_DRIVE'
    return "No network: load or train one", 'ERROR'


class COURTSIDE_PT_network(SidebarPanel, bpy.types.Panel):
    bl_idname = "COURTSIDE_PT_network"
    bl_label = "Network"

    def draw(self, context):
        layout = self.layout
        network = context.scene.courtside.network
        col = layout.column(align=True)
        col.operator(COURTSIDE_OT_load_network.bl_idname, text="Load Network...", icon='FILE_FOLDER')
        if default_network_path() is not None:
            col.operator(COURTSIDE_OT_load_default_network.bl_idname, icon='PRESET')
        if not network.filepath and not network.is_default:
            text, icon = network_status(context.scene)
            layout.label(text=text, icon=icon)
            return
        box = layout.box()
        col = box.column(align=True)
        title = f"{network.name} (default)" if network.is_default else network.name
        col.label(text=title, icon='NETWORK_DRIVE')
        col.label(text=f"{network.experts} experts, hidden {network.hidden}")
        col.label(text=f"{network.inputs} inputs, {network.outputs} outputs, gating {network.gating_inputs}")
        col.label(text=f"Trained on: {network.clips or 'clips unknown'}")
        dataset = f"dataset {network.dataset_hash[:12]}" if network.dataset_hash else "dataset unknown"
        col.label(text=f"{dataset}, {network.dataset_rows} rows, {network.bones} bones")
        extra = ", control model" if network.has_control_model else ""
        col.label(text=f"{network.size_mb:.2f} MB, {network.dtype}{extra}")
        path = network_path(context.scene)
        if path is None or not path.is_file():
            col.alert = True
            col.label(text="The bundle file is missing", icon='ERROR')


classes = (COURTSIDE_OT_load_network, COURTSIDE_OT_load_default_network, COURTSIDE_PT_network)
