"""Retarget operators on the active (target) armature, settings in `object.courtside_retarget`:

 - `courtside.retarget_auto_map`: the bone map rows from the bone names (`core.roles`);
 - `courtside.retarget_save_map` / `courtside.retarget_load_map`: the rows as a JSON preset;
 - `courtside.retarget_take`: the source armature's take onto this one, baked to an Action and a strip
   of its Courtside NLA track (`jobs.retarget`; a generated Rigify rig: onto its FK controls, the limbs
   switched to FK on the strip); UNDO. A refused target is reported, nothing changed.
"""
from __future__ import annotations

from pathlib import Path

import bpy

from ...core.errors import CourtsideError
from ...core.retarget_map import CHAINS, BoneMap, read_bone_map, save_bone_map
from ..data.takes import take_from_armature
from ..jobs import retarget as job
from .bake_ops import active_armature, bake_options
from .reporting import reports_errors

MULTI_SEPARATOR = ","


def bone_map_of(obj) -> BoneMap:
    """The rows of the armature's retarget settings as a BoneMap."""
    settings = obj.courtside_retarget
    chains = {row.chain: [b.strip() for b in row.bones.split(MULTI_SEPARATOR) if b.strip()] for row in settings.rows}
    return BoneMap(name=settings.map_name or obj.name, chains={c: v for c, v in chains.items() if v})


def set_rows(obj, bone_map: BoneMap) -> None:
    settings = obj.courtside_retarget
    settings.rows.clear()
    for chain in CHAINS:
        row = settings.rows.add()
        row.chain = chain
        row.bones = f"{MULTI_SEPARATOR} ".join(bone_map.bones(chain))
    settings.active_row = 0


def is_rigify_rig(obj) -> bool:
    """A rig Rigify generated: the take goes onto its FK controls (for the panel's note)."""
    return job.is_rigify_rig(obj)


class _OnArmature:
    @classmethod
    def poll(cls, context):
        return active_armature(context) is not None


class COURTSIDE_OT_retarget_auto_map(_OnArmature, bpy.types.Operator):
    bl_idname = "courtside.retarget_auto_map"
    bl_label = "Auto Map"
    bl_description = "Fill the bone map from the armature's bone names (Rigify, Mixamo, Unreal, Biped, .L/.R, ...)"
    bl_options = {'REGISTER', 'UNDO'}

    @reports_errors
    def execute(self, context):
        obj = active_armature(context)
        bone_map = job.automatic_map(obj)
        set_rows(obj, bone_map)
        missing = bone_map.missing()
        if missing:
            self.report({'WARNING'}, f"no bones found for {', '.join(missing)}: map them by hand")
        else:
            self.report({'INFO'}, f"mapped {len(bone_map.chains)} chains")
        return {'FINISHED'}


class COURTSIDE_OT_retarget_save_map(_OnArmature, bpy.types.Operator):
    bl_idname = "courtside.retarget_save_map"
    bl_label = "Save Bone Map"
    bl_description = "Save the bone map as a JSON preset in a folder (the file is named after the map)"
    directory: bpy.props.StringProperty(subtype='DIR_PATH')

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    @reports_errors
    def execute(self, context):
        path = save_bone_map(Path(bpy.path.abspath(self.directory)), bone_map_of(active_armature(context)))
        self.report({'INFO'}, f"saved {path}")
        return {'FINISHED'}


class COURTSIDE_OT_retarget_load_map(_OnArmature, bpy.types.Operator):
    bl_idname = "courtside.retarget_load_map"
    bl_label = "Load Bone Map"
    bl_description = "Load a bone map JSON preset into the rows"
    bl_options = {'REGISTER', 'UNDO'}
    filepath: bpy.props.StringProperty(subtype='FILE_PATH')
    filter_glob: bpy.props.StringProperty(default="*.json", options={'HIDDEN'})

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    @reports_errors
    def execute(self, context):
        obj = active_armature(context)
        bone_map = read_bone_map(Path(bpy.path.abspath(self.filepath)))
        set_rows(obj, bone_map)
        obj.courtside_retarget.map_name = bone_map.name
        return {'FINISHED'}


class COURTSIDE_OT_retarget_take(_OnArmature, bpy.types.Operator):
    bl_idname = "courtside.retarget_take"
    bl_label = "Retarget Take"
    bl_description = ("Move the source armature's take onto this armature (world rotations relative to each "
                      "rest, root motion scaled by leg length, contacts by IK) and bake it to an Action and "
                      "a Courtside NLA strip")
    bl_options = {'REGISTER', 'UNDO'}

    @reports_errors
    def execute(self, context):
        obj = active_armature(context)
        settings = obj.courtside_retarget
        bone_map = bone_map_of(obj) if len(settings.rows) else None
        if settings.source is None or settings.source == obj:
            raise CourtsideError("pick the source armature (the one that holds the take), not this one")
        wm = context.window_manager
        wm.progress_begin(0, 1)
        try:
            take = take_from_armature(context.scene, settings.source)
            result, baked = job.retarget_onto(context.scene, take, obj, bone_map, ik=settings.use_ik,
                                              **bake_options(context, take))
        finally:
            wm.progress_end()
        onto = f"'{obj.name}''s FK controls (limbs switched to FK on the strip)" if job.is_rigify_rig(obj) \
            else f"'{obj.name}'"
        self.report({'INFO'}, f"Retargeted '{take.name}' onto {onto} as '{baked.action.name}' "
                              f"(leg ratio {result.leg_ratio:.3f}, frames {baked.frame_start}-{baked.frame_end:g})")
        return {'FINISHED'}


classes = (COURTSIDE_OT_retarget_auto_map, COURTSIDE_OT_retarget_save_map, COURTSIDE_OT_retarget_load_map,
           COURTSIDE_OT_retarget_take)
