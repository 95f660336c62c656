"""The scene's network: loading and caching model bundles, the default network, what the scene shows.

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

from ...core.bundle import Bundle, array_json, load_bundle
from ...core.errors import CourtsideError
from ...core.presets import shipped_folder
from . import library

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
    entry = library.active_entry(context)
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


def scene_bundle(context) -> Bundle:
    """The scene's network, loading the default one when none is loaded."""
    bundle = active_bundle(context.scene)
    if bundle is None:
        path = default_network_path()
        if path is None:
            raise CourtsideError("no network is loaded and no default network is installed")
        bundle = load_into_scene(context, path, is_default=True)
    return bundle


def network_status(scene) -> tuple[str, str]:
    """(text, icon): the network live sessions and synthesis bakes of this scene use. One wording for
    the Network and the Live panels: with nothing loaded, the shipped default is used when needed."""
    network = scene.courtside.network
    if network.filepath or network.is_default:
        return (f"{network.name} (default)" if network.is_default else network.name), 'NETWORK_DRIVE'
    if default_network_path() is not None:
        return "Default network (shipped, loads when first used)", 'NETWORK_DRIVE'
    return "No network: load or train one", 'ERROR'
