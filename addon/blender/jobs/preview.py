"""A Workbench contact sheet of a motion: a grid of rendered frames in one PNG, to look at a bake.

Armatures do not render, so the character gets a body: the mannequin generated for its skeleton
(`core.mannequin`: capsule limbs, rounded-box pelvis, torso, hands and feet, a head sphere, smooth
weights; `data.mesh.mannequin_object`), deformed by an Armature modifier (so it follows any Action
or NLA strip). Each cell is rendered with an orthographic camera that follows the character's body (the
bone with the hips role: the pelvis under a root-motion rig's root, a generated Rigify rig's torso; else
the root bone), from the side, with the time and the strongest action label stamped into the cell.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import bpy
import numpy as np

from ...core.atomic import write_atomic_path
from ...core.errors import CourtsideError
from ...core.labels import LABELS
from ...core.retarget_map import auto_map
from ..data.armature import armature_skeleton, bone_order
from ..data.mesh import mannequin_object

CAMERA_NAME = "Courtside Preview Camera"
SHEET_VIEW_M = 2.6  # height of the world seen in one cell (orthographic scale)
VIEW_ROTATION = (np.radians(72.0), 0.0, np.radians(-35.0))  # camera Euler XYZ: a 3/4 view from the front left, above


def _camera(scene):
    camera = bpy.data.objects.get(CAMERA_NAME)
    if camera is None:
        camera = bpy.data.objects.new(CAMERA_NAME, bpy.data.cameras.new(CAMERA_NAME))
        scene.collection.objects.link(camera)
    camera.data.type = 'ORTHO'
    camera.data.ortho_scale = SHEET_VIEW_M
    camera.rotation_mode = 'XYZ'
    camera.rotation_euler = VIEW_ROTATION
    return camera


def _view_direction() -> np.ndarray:
    """Where the preview camera looks (its local -Z) in the world."""
    from mathutils import Euler, Vector
    return np.array(Euler(VIEW_ROTATION, 'XYZ').to_matrix() @ Vector((0.0, 0.0, -1.0)))


def _floor(scene):
    name = "Courtside Preview Floor"
    floor = bpy.data.objects.get(name)
    if floor is None:
        mesh = bpy.data.meshes.new(name)
        s = 30.0
        mesh.from_pydata([(-s, -s, 0), (s, -s, 0), (s, s, 0), (-s, s, 0)], [], [(0, 1, 2, 3)])
        floor = bpy.data.objects.new(name, mesh)
        scene.collection.objects.link(floor)
        floor.color = (0.72, 0.52, 0.32, 1.0)  # a maple court
    return floor


def _setup_render(scene, width: int, height: int) -> None:
    scene.render.engine = 'BLENDER_WORKBENCH'
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = 'PNG'
    scene.render.image_settings.color_mode = 'RGB'
    shading = scene.display.shading
    shading.light = 'STUDIO'
    shading.color_type = 'OBJECT'
    shading.show_shadows = True
    shading.show_cavity = False
    if scene.world is None:
        scene.world = bpy.data.worlds.new("Courtside Preview")
    scene.world.color = (0.05, 0.055, 0.065)
    render = scene.render
    render.use_stamp = True
    for flag in ("date", "time", "render_time", "frame", "frame_range", "memory", "hostname", "camera", "lens",
                 "scene", "marker", "filename", "sequencer_strip"):
        setattr(render, f"use_stamp_{flag}", False)
    render.use_stamp_note = True
    render.stamp_font_size = max(12, height // 22)


def follow_bone(armature) -> str:
    """The bone the preview camera follows: the one with the hips role (`core.retarget_map.auto_map` on the
    names: a root-motion rig's pelvis, not its root on the floor; a generated Rigify rig's torso, not its
    root, which stays), else the first parentless bone."""
    bones = armature.data.bones
    try:
        hips = auto_map(armature_skeleton(armature, [bones[i].name for i in bone_order(bones)])).chains.get("hips")
    except CourtsideError:  # a control rig with controls missing: no role to read
        hips = None
    if hips and hips[0] in armature.pose.bones:
        return hips[0]
    return next(b.name for b in armature.pose.bones if b.parent is None)


def _followed(armature, bone: str) -> np.ndarray:
    """Where the followed bone's head is in the world, as the current frame poses it."""
    return np.array(armature.matrix_world @ armature.pose.bones[bone].head)


def _cell_note(frame_index: int, fps: float, labels: np.ndarray | None) -> str:
    note = f"{frame_index / fps:5.2f} s"
    if labels is not None and 0 <= frame_index < len(labels):
        k = int(np.argmax(labels[frame_index]))
        note += f"  {LABELS[k]}"
    return note


def render_contact_sheet(scene, armature, path, frames, *, fps: float, first_frame: int = 1, columns: int = 4,
                         cell: tuple[int, int] = (320, 400), labels: np.ndarray | None = None) -> Path:
    """Render `frames` (indices into the motion; frame i plays at scene frame first_frame + i) of
    `armature` and write them as one PNG grid to `path` (temporary name, then renamed).
    The scene's render settings, camera and frame are restored afterwards."""
    path = Path(path)
    frames = [int(f) for f in frames]
    if not frames:
        raise CourtsideError("no frames to render for the contact sheet", path)
    mannequin_object(armature)
    _floor(scene)
    ball = armature.get("courtside_ball")
    if ball is not None:
        ball.color = (0.95, 0.42, 0.08, 1.0)  # a basketball
    saved_camera, saved_frame = scene.camera, scene.frame_current
    saved_engine = scene.render.engine
    saved_size = (scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage)
    saved_path, saved_stamp = scene.render.filepath, scene.render.use_stamp
    camera = _camera(scene)
    scene.camera = camera
    view = _view_direction()
    followed = follow_bone(armature)
    width, height = cell
    _setup_render(scene, width, height)
    rows = -(-len(frames) // columns)
    sheet = np.ones((rows * height, columns * width, 4), dtype=np.float32)
    sheet[..., :3] = 0.1
    try:
        with tempfile.TemporaryDirectory(prefix="courtside_sheet_") as tmp:
            for k, frame_index in enumerate(frames):
                scene.frame_set(first_frame + frame_index)
                target = _followed(armature, followed)
                target[2] = 0.8
                camera.location = tuple(target - 10.0 * view)
                scene.render.stamp_note_text = _cell_note(frame_index, fps, labels)
                scene.render.filepath = os.path.join(tmp, f"cell_{k:03d}.png")
                bpy.ops.render.render(write_still=True)
                image = bpy.data.images.load(scene.render.filepath)
                try:
                    pixels = np.empty(width * height * 4, dtype=np.float32)
                    image.pixels.foreach_get(pixels)
                finally:
                    bpy.data.images.remove(image)
                row, col = divmod(k, columns)
                y0 = (rows - 1 - row) * height  # Blender images start at the bottom row
                sheet[y0:y0 + height, col * width:(col + 1) * width] = pixels.reshape(height, width, 4)
            _save_png(sheet, path)
    finally:
        scene.camera = saved_camera
        scene.render.engine = saved_engine
        scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = saved_size
        scene.render.filepath, scene.render.use_stamp = saved_path, saved_stamp
        scene.frame_set(saved_frame)
    return path


def _save_png(pixels: np.ndarray, path: Path) -> None:
    """Write (H, W, 4) pixels (bottom row first, as Blender stores them) through a temporary name."""
    height, width = pixels.shape[:2]
    image = bpy.data.images.new("Courtside contact sheet", width, height, alpha=False)

    def save(tmp: Path) -> None:
        image.filepath_raw = str(tmp)
        image.file_format = 'PNG'
        try:
            image.save()
        except RuntimeError as exc:
            raise CourtsideError(f"cannot write the contact sheet ({exc})", path) from None

    try:
        image.pixels.foreach_set(pixels.ravel())
        write_atomic_path(path, save)
    finally:
        bpy.data.images.remove(image)


__all__ = ["follow_bone", "render_contact_sheet"]
