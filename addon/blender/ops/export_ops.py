"""Export: `courtside.export_usd` / `courtside.export_exr` write the baked takes of the active armature
(`data.takes`) to UsdSkel (`addon.exporters.usd_skel.write_usd`, with a skinned body: the
mannequin, the armature's own meshes or none) or an EXR bone texture
(`exr_texture.write_bone_texture`); `export_usd` can instead run Blender's own USD exporter for the
whole scene.
"""
from __future__ import annotations

from pathlib import Path

import bpy
from bpy_extras.io_utils import ExportHelper

from ...core.atomic import write_atomic_path
from ...core.errors import CourtsideError
from ...core.mannequin import build_mannequin
from ...core.retime import common_rate
from ..data import takes
from ..data.control_rig import scene_fps
from ..data.mesh import armature_meshes
from ..data.takes import ALL_TAKES
from .bake_ops import active_armature
from .reporting import reports_errors

# The exporters are also a Python API (keyword `overwrite=True`); in the UI the same choice is a checkbox.
OVERWRITE_HINT = "tick Overwrite in the export options (file browser side panel) to replace it"


class _Export(ExportHelper):
    """Shared by the export operators: an existing file's error says what to do in the UI."""

    @staticmethod
    def error_wording(error: CourtsideError) -> str:
        return str(error).replace("pass overwrite=True to replace it", OVERWRITE_HINT)

    @classmethod
    def poll(cls, context):
        if active_armature(context) is None:
            cls.poll_message_set("Make the armature whose takes to export the active object")
            return False
        return True


_TAKE_ITEMS: list = []


def _take_items(self, context, with_all: bool):
    global _TAKE_ITEMS
    armature = active_armature(context) if context is not None else None
    items = [(ALL_TAKES, "All Baked Takes", "Every strip of the Courtside track, one USD variant each")] \
        if with_all else []
    if armature is not None:
        for strip in takes.baked_strips(armature):
            name = str(strip.action.get(takes.TAKE_KEY) or strip.action.name)
            items.append((name, name, f"Strip '{strip.name}', Action '{strip.action.name}'"))
        if not takes.baked_strips(armature) and armature.animation_data and armature.animation_data.action:
            action = armature.animation_data.action
            items.append((action.name, action.name, "The armature's active Action"))
    _TAKE_ITEMS = items or [('NONE', "(nothing baked)", "")]
    return _TAKE_ITEMS


def _usd_take_items(self, context):
    return _take_items(self, context, True)


def _exr_take_items(self, context):
    return _take_items(self, context, False)


def blender_usd_export(path: Path, overwrite: bool) -> None:
    """Blender's own USD exporter for the whole scene (meshes included), written to a temporary name in the
    same folder and renamed, so a failed export leaves no half-written file."""
    if path.suffix.lower() not in (".usd", ".usda", ".usdc"):
        raise CourtsideError(f"a USD file must end in .usd, .usda or .usdc, not '{path.suffix}'", path)
    if path.exists() and not overwrite:
        raise CourtsideError(f"the file exists; {OVERWRITE_HINT}", path)
    if not path.parent.is_dir():
        raise CourtsideError("no such folder", path.parent)
    def export(temporary: Path) -> None:
        try:
            status = bpy.ops.wm.usd_export(filepath=str(temporary), export_animation=True,
                                           selected_objects_only=False, check_existing=False)
        except RuntimeError as error:
            raise CourtsideError(f"Blender's USD exporter failed: {str(error).strip().splitlines()[-1]}",
                                 path) from None
        if 'FINISHED' not in status:
            raise CourtsideError("Blender's USD exporter wrote nothing", path)

    write_atomic_path(path, export)


class COURTSIDE_OT_export_usd(_Export, bpy.types.Operator):
    """Export the active armature's baked takes to USD (UsdSkel: one skeleton, a variant per take, the ball
    and the signals), or the whole scene with Blender's USD exporter"""

    bl_idname = "courtside.export_usd"
    bl_label = "Export USD"
    bl_options = {'REGISTER', 'UNDO'}

    filename_ext = ".usda"
    check_extension = None  # .usd, .usda and .usdc are all fine: leave what the user typed
    filter_glob: bpy.props.StringProperty(default="*.usd;*.usda;*.usdc", options={'HIDDEN'})
    take: bpy.props.EnumProperty(name="Takes", items=_usd_take_items,
                                 description="Which baked take(s) to export")
    up_axis: bpy.props.EnumProperty(name="Up Axis", default='Z', items=[
        ('Z', "Z Up", "Blender's axes"), ('Y', "Y Up", "Game engines' axes (-90 degrees about X)")])
    overwrite: bpy.props.BoolProperty(name="Overwrite", description="Replace the file when it exists")
    mesh: bpy.props.EnumProperty(
        name="Mesh", default='MANNEQUIN', description="The skinned body bound to the skeleton (/Character/Body)",
        items=[('MANNEQUIN', "Mannequin", "A capsule body generated for the skeleton, as in the contact sheet"),
               ('ARMATURE', "Armature's Meshes", "The meshes the armature deforms (Armature modifier), with "
                                                 "their vertex-group weights (4 strongest per vertex)"),
               ('NONE', "None", "The skeleton and its animation only")])
    # One USD stage has one time-code rate: a baked CMU clip (120 fps) beside live and synthesis takes
    # (30 fps) is resampled here instead of refused.
    rate: bpy.props.EnumProperty(
        name="Frame Rate", default='SCENE',
        description="When the takes have different frame rates, resample them to one (rotations slerp, "
                    "translations and ball linear, contacts and labels nearest frame)",
        items=[('SCENE', "Scene Rate", "The scene's frame rate (Output Properties)"),
               ('LOWEST', "Lowest Take Rate", "The slowest take's rate: faster takes are downsampled"),
               ('HIGHEST', "Highest Take Rate", "The fastest take's rate: slower takes get in-between frames")])
    use_blender_exporter: bpy.props.BoolProperty(
        name="Blender's USD Exporter",
        description="Export the whole scene (meshes, materials, armatures) with Blender's own USD exporter instead "
                    "of Courtside's UsdSkel takes")

    @reports_errors
    def execute(self, context):
        path = Path(bpy.path.abspath(self.filepath))
        if path.name and not path.suffix:
            path = path.with_suffix(self.filename_ext)
        if self.use_blender_exporter:
            blender_usd_export(path, self.overwrite)
            self.report({'INFO'}, f"Exported the scene with Blender's USD exporter to {path}")
            return {'FINISHED'}
        from ...exporters.usd_skel import write_usd  # noqa: PLC0415 - loads pxr only when exporting
        chosen = takes.takes_to_export(context.scene, active_armature(context), self.take)
        chosen, resampled = common_rate(chosen, scene_fps(context.scene), mode=self.rate.lower())
        skeleton = chosen[0].skeleton
        body = {'MANNEQUIN': lambda: build_mannequin(skeleton),
                'ARMATURE': lambda: armature_meshes(active_armature(context), skeleton.names),
                'NONE': lambda: None}[self.mesh]()
        write_usd(path, chosen, up_axis=self.up_axis, overwrite=self.overwrite, mesh=body)
        done = "; ".join(resampled)
        with_body = f", body '{body.name}' ({len(body.points):,} points)" if body is not None else ""
        self.report({'INFO'}, f"Exported {len(chosen)} take(s) ({', '.join(t.name for t in chosen)}) at "
                              f"{chosen[0].fps:g} fps{with_body} to {path}" + (f" ({done})" if done else ""))
        return {'FINISHED'}


class COURTSIDE_OT_export_exr(_Export, bpy.types.Operator):
    """Export one baked take of the active armature as an EXR bone texture (a row per frame, a column per bone)"""

    bl_idname = "courtside.export_exr"
    bl_label = "Export EXR Bone Texture"
    bl_options = {'REGISTER', 'UNDO'}

    filename_ext = ".exr"
    filter_glob: bpy.props.StringProperty(default="*.exr", options={'HIDDEN'})
    take: bpy.props.EnumProperty(name="Take", items=_exr_take_items, description="Which baked take to export")
    space: bpy.props.EnumProperty(name="Space", default='world', items=[
        ('world', "World", "World positions and rotations"), ('local', "Local", "Local translations and rotations")])
    overwrite: bpy.props.BoolProperty(name="Overwrite", description="Replace the file when it exists")

    @reports_errors
    def execute(self, context):
        path = Path(bpy.path.abspath(self.filepath))
        from ...exporters.exr_texture import write_bone_texture  # noqa: PLC0415
        take = takes.takes_to_export(context.scene, active_armature(context), self.take)[0]
        write_bone_texture(path, take, overwrite=self.overwrite, space=self.space)
        self.report({'INFO'}, f"Exported '{take.name}' ({take.frames} frames, {len(take.skeleton)} bones) to {path}")
        return {'FINISHED'}


classes = (COURTSIDE_OT_export_usd, COURTSIDE_OT_export_exr)
