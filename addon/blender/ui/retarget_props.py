"""The retarget settings on a target armature (`object.courtside_retarget`): the source armature and
the bone map as editable rows (one per body chain: its bones, comma-separated for spine and neck)."""
from __future__ import annotations

import bpy


def _is_armature(_self, obj):
    return obj.type == 'ARMATURE'


class COURTSIDE_PG_bone_map_row(bpy.types.PropertyGroup):
    chain: bpy.props.StringProperty(name="Chain", description="The body chain (a role)")
    bones: bpy.props.StringProperty(name="Bones", description="The target's bones for this chain, root end first "
                                    "(several, comma-separated, for the spine and the neck)")


class COURTSIDE_PG_retarget(bpy.types.PropertyGroup):
    source: bpy.props.PointerProperty(name="Source", type=bpy.types.Object, poll=_is_armature,
                                      description="The armature that holds the take (its active Action, "
                                                  "else its last Courtside strip)")
    rows: bpy.props.CollectionProperty(type=COURTSIDE_PG_bone_map_row)
    active_row: bpy.props.IntProperty(name="Chain", min=0)
    use_ik: bpy.props.BoolProperty(name="Contacts", default=True,
                                   description="Pin planted feet and keep a held ball in the hand (IK)")
    map_name: bpy.props.StringProperty(name="Map Name", default="my rig",
                                       description="The bone map's name (its preset file name)")


classes = (COURTSIDE_PG_bone_map_row, COURTSIDE_PG_retarget)


def register_properties():
    bpy.types.Object.courtside_retarget = bpy.props.PointerProperty(type=COURTSIDE_PG_retarget)


def unregister_properties():
    del bpy.types.Object.courtside_retarget
