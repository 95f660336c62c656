"""The clip import as a job of small steps, driven by the operator (sync or one step per timer tick).

Phase 1 reads every file into a core Clip (FBX through Blender's importer, sampled with
`data.convert.clip_from_armature`: the only Blender data made before phase 2). Phase 2 makes
armatures, Actions and library entries. Any failure, or a cancel, rolls back to the state before
the job: no new objects, armatures, Actions or entries.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import bpy

from ...core.clip import Clip
from ...core.errors import CourtsideError
from ...core.fbx_check import check_fbx
from ...core.library import BLENDER_MOCAP_EXTENSIONS, load_clip, prepare_clip, summarize
from ...core.sidecar import folder_is_writable, new_sidecar, read_sidecar, sidecar_path, write_sidecar
from ..data import anim, convert
from ..data.library import load_from_sidecar
from .errors import unexpected


# ID collections an import may add to (FBX files can bring meshes, materials, images, ...).
_ID_COLLECTIONS = ("objects", "armatures", "actions", "meshes", "materials", "images", "textures",
                   "node_groups", "cameras", "lights", "collections", "curves", "shape_keys")


class DataSnapshot:
    """What existed before the job, so everything made after it can be removed again."""

    def __init__(self, scene):
        self.ids = {name: {i.as_pointer() for i in getattr(bpy.data, name)}
                    for name in _ID_COLLECTIONS if hasattr(bpy.data, name)}
        self.clip_count = len(scene.courtside.clips)
        self.active_clip_index = scene.courtside.active_clip_index
        self.frames = (scene.frame_start, scene.frame_end, scene.frame_current)
        self.rate = (scene.render.fps, scene.render.fps_base)

    def new_ids(self) -> list:
        return [i for name, before in self.ids.items() for i in getattr(bpy.data, name)
                if i.as_pointer() not in before]

    def remove_new_ids(self) -> None:
        # Shape keys go with their meshes; the rest are removed together (users resolved at once).
        removable = [i for i in self.new_ids() if not isinstance(i, bpy.types.Key)]
        if removable:
            bpy.data.batch_remove(removable)

    def restore(self, scene) -> None:
        library = scene.courtside
        while len(library.clips) > self.clip_count:
            library.clips.remove(len(library.clips) - 1)
        self.remove_new_ids()
        if library.active_clip_index != self.active_clip_index:
            library.active_clip_index = self.active_clip_index
        scene.frame_start, scene.frame_end, scene.frame_current = self.frames
        scene.render.fps, scene.render.fps_base = self.rate


# -- FBX through Blender's importer ---------------------------------------------------------------

def _importer_problem(error: RuntimeError) -> str:
    """One line from a bpy.ops RuntimeError: the report, or the last line of a Python traceback."""
    lines = [line.strip() for line in str(error).strip().splitlines() if line.strip()]
    if not lines:
        return "unknown error"
    line = lines[-1] if "Traceback" in lines[0] else lines[0]
    return line.removeprefix("Error: ")


@dataclass
class FbxArmature:
    """What Blender's FBX importer made for one file, and the clip sampled from it."""

    obj: object
    clip: Clip
    imported_actions: list = field(default_factory=list)


def import_fbx(context, path: Path) -> FbxArmature:
    """Import an FBX with Blender's importer and sample its animated armature into a Clip."""
    check_fbx(path)  # the importer trusts the file: junk offsets send it allocating gigabytes
    before = {a.as_pointer() for a in bpy.data.objects}
    try:
        result = bpy.ops.import_scene.fbx(filepath=str(path), use_anim=True)
    except RuntimeError as error:  # the importer's ERROR report, or its Python exception
        raise CourtsideError(f"Blender's FBX importer failed: {_importer_problem(error)}", path) from None
    if 'FINISHED' not in result:
        raise CourtsideError("Blender's FBX importer could not read the file", path)
    new = [o for o in bpy.data.objects if o.as_pointer() not in before]
    armatures = [o for o in new if o.type == 'ARMATURE']
    animated = [o for o in armatures if o.animation_data and o.animation_data.action]
    if not armatures:
        raise CourtsideError("the FBX file holds no armature", path)
    if not animated:
        raise CourtsideError("the FBX armature has no animation", path)
    if len(animated) > 1:
        raise CourtsideError(f"the FBX file holds {len(animated)} animated armatures; one per file is supported",
                             path)
    obj = animated[0]
    action = obj.animation_data.action
    start, end = (int(round(f)) for f in action.frame_range)
    scene = context.scene
    fps = scene.render.fps / scene.render.fps_base  # the importer set the file's rate
    clip = convert.clip_from_armature(scene, obj, range(start, end + 1), fps, path.stem, str(path))
    return FbxArmature(obj=obj, clip=clip, imported_actions=[action])


@dataclass
class ParsedClip:
    path: Path
    clip: Clip
    sidecar: dict | None  # read once, in phase 1
    fbx: FbxArmature | None = None  # the armature Blender's FBX importer made for it


class ImportJob:
    """Import `paths` into the scene's clip library, one `step()` at a time.

    `step()` returns True when the job is done; a CourtsideError from it has already rolled back.
    """

    def __init__(self, context, paths, *, remove_tpose=True, write_sidecars=True, skip_bad_files=False,
                 sidecar_folder=None):
        self.paths = [Path(p) for p in paths]
        self.remove_tpose = remove_tpose
        self.write_sidecars = write_sidecars
        self.skip_bad_files = skip_bad_files
        self.sidecar_folder = sidecar_folder
        self.parsed: list[ParsedClip] = []
        self.built: list[ParsedClip] = []
        self.entries: list[str] = []  # names of the library entries made
        self.warnings: list[str] = []
        self.skipped: list[str] = []
        self.error: CourtsideError | None = None
        self.done = False
        self.started = time.perf_counter()
        self.seconds = 0.0
        self._snapshot = DataSnapshot(context.scene)
        self._read_index = 0
        self._build_index = 0
        self._steps = 0
        if not self.paths:
            raise CourtsideError(f"no mocap files to import ({', '.join(BLENDER_MOCAP_EXTENSIONS)})")

    # -- progress ----------------------------------------------------------------------------

    @property
    def progress(self) -> float:
        """0 to 1: a read and a build step per file, then the finish."""
        return 1.0 if self.done else min(1.0, self._steps / (2 * len(self.paths) + 1))

    @property
    def status(self) -> str:
        count = len(self.paths)
        if self._read_index < count:
            return f"Courtside: reading {self.paths[self._read_index].name} ({self._read_index + 1}/{count})"
        if self._build_index < len(self.parsed):
            item = self.parsed[self._build_index]
            return f"Courtside: building {item.clip.name} ({self._build_index + 1}/{len(self.parsed)})"
        return "Courtside: finishing"

    @property
    def summaries(self):
        return [summarize(item.clip) for item in self.built]

    # -- running -----------------------------------------------------------------------------

    def run(self, context) -> None:
        while not self.step(context):
            pass

    def step(self, context) -> bool:
        if self.done:
            return True
        path = None
        self._steps += 1
        try:
            if self._read_index < len(self.paths):
                path = self.paths[self._read_index]
                self._read_next(context, path)
            elif self._build_index < len(self.parsed):
                path = self.parsed[self._build_index].path
                self._build_next(context)
            else:
                self._finish(context)
        except CourtsideError as error:
            self._fail(context, error)
        except Exception as error:  # a bug or a Blender failure: still roll back, still no traceback in the UI
            self._fail(context, unexpected(error, path))
        return self.done

    def rollback(self, context) -> None:
        """Undo everything the job made (cancel, or a failure)."""
        self._snapshot.restore(context.scene)
        self.built.clear()
        self.entries.clear()

    def _fail(self, context, error: CourtsideError) -> None:
        self.rollback(context)
        self.error = error
        self.seconds = time.perf_counter() - self.started
        raise error

    # -- phase 1: read -----------------------------------------------------------------------

    def _read_next(self, context, path: Path) -> None:
        self._read_index += 1
        before = DataSnapshot(context.scene) if path.suffix.lower() == ".fbx" else None
        try:
            self.parsed.append(self._read(context, path))
        except CourtsideError as error:
            if before is not None:  # a half-done FBX import leaves objects behind
                before.remove_new_ids()
            if not self.skip_bad_files:
                raise
            self.skipped.append(str(path))
            self.warnings.append(f"skipped {error}")

    def _read(self, context, path: Path) -> ParsedClip:
        suffix = path.suffix.lower()
        if suffix not in BLENDER_MOCAP_EXTENSIONS:
            raise CourtsideError(f"unsupported file type '{path.suffix}' (Courtside imports "
                                 f"{', '.join(BLENDER_MOCAP_EXTENSIONS)})", path)
        if not path.is_file():
            raise CourtsideError("no such file", path)
        side_file = sidecar_path(path, self.sidecar_folder)
        sidecar = read_sidecar(side_file)
        if suffix != ".fbx":  # BVH and joint-position files: the core readers
            clip = load_clip(path, remove_tpose=self.remove_tpose, sidecar_folder=self.sidecar_folder,
                             sidecar=sidecar or {})
            return ParsedClip(path, clip, sidecar)
        fbx = import_fbx(context, path)
        clip = prepare_clip(fbx.clip, sidecar, self.remove_tpose, side_file)
        fbx.clip = clip
        return ParsedClip(path, clip, sidecar, fbx)

    # -- phase 2: build ----------------------------------------------------------------------

    def _build_next(self, context) -> None:
        item = self.parsed[self._build_index]
        self._build_index += 1
        if item.fbx is not None:
            obj = item.fbx.obj
            obj[convert.SIGNATURE_KEY] = item.clip.skeleton.signature()
        else:
            obj = convert.armature_for_skeleton(context, item.clip.skeleton, "Mocap Rig")
        action = convert.write_clip_action(item.clip, obj, item.clip.name)
        if item.fbx is not None:  # the importer's Action is replaced by the prepared clip's
            for imported in item.fbx.imported_actions:
                bpy.data.actions.remove(imported)
            anim.assign_action(obj, action)
        entry = context.scene.courtside.clips.add()
        entry.fill_from(item.clip, obj, action)
        # Labels and contacts a sidecar already holds (an earlier analysis or the user's edits).
        self.warnings += load_from_sidecar(entry, item.sidecar)
        self.entries.append(entry.name)
        self.built.append(item)

    # -- finish ------------------------------------------------------------------------------

    def _finish(self, context) -> None:
        if not self.built:
            raise CourtsideError("no clip could be imported")
        if self.write_sidecars:
            self._write_sidecars()
        library = context.scene.courtside
        library.active_clip_index = len(library.clips) - 1  # shows the last clip (update callback)
        obj = library.clips[-1].armature
        if obj is not None and obj.name in context.view_layer.objects:
            for other in context.view_layer.objects:
                other.select_set(False)
            obj.select_set(True)
            context.view_layer.objects.active = obj
        self.done = True
        self.seconds = time.perf_counter() - self.started

    def _write_sidecars(self) -> None:
        """A sidecar for each clip that has none yet; a read-only folder is one warning, not a failure."""
        unwritable: dict[Path, str] = {}
        for item in self.built:
            target = sidecar_path(item.path, self.sidecar_folder)
            if target.exists() or target.parent in unwritable:
                continue
            if not target.parent.is_dir():
                unwritable[target.parent] = "no such folder"
                continue
            if not folder_is_writable(target.parent):
                unwritable[target.parent] = "read-only folder"
                continue
            try:
                write_sidecar(target, new_sidecar(item.path))
            except CourtsideError as error:
                unwritable[target.parent] = error.problem
        for folder, problem in unwritable.items():
            self.warnings.append(f"{folder}: sidecars not written ({problem})")
