"""The Bake & Export panel: the bake settings (`scene.courtside_bake`), the bake buttons, the armature's
baked takes and the exports."""
from __future__ import annotations

import bpy

from ..data.takes import TRACK, baked_strips
from ..ops import bake_ops, export_ops
from ..ops.bake_ops import active_armature
from .panels import SidebarPanel


class COURTSIDE_PT_bake(SidebarPanel, bpy.types.Panel):
    bl_idname = "COURTSIDE_PT_bake"
    bl_label = "Bake & Export"

    @classmethod
    def poll(cls, context):
        return super().poll(context) and getattr(context.scene, "courtside_bake", None) is not None

    def draw(self, context):
        layout = self.layout
        settings = context.scene.courtside_bake
        armature = active_armature(context)
        layout.label(text=f"Onto: {armature.name}" if armature else "Make an armature active", icon='ARMATURE_DATA')
        col = layout.column(align=True)
        col.use_property_split = True
        col.use_property_decorate = False
        col.prop(settings, "take_name", text="Take")
        row = col.row(align=True, heading="Start Frame")
        row.prop(settings, "use_frame_start", text="")
        sub = row.row(align=True)
        sub.active = settings.use_frame_start
        sub.prop(settings, "frame_start", text="")
        col.prop(settings, "real_time")
        col.prop(settings, "use_ball")
        row = col.row(align=True, heading="Reduce Keys")
        row.prop(settings, "use_reduce", text="")
        sub = row.row(align=True)
        sub.active = settings.use_reduce
        sub.prop(settings, "reduce_error", text="")

        box = layout.box()
        box.label(text="Synthesis", icon='ARMATURE_DATA')
        col = box.column(align=True)
        col.use_property_split = True
        col.use_property_decorate = False
        col.prop(settings, "seconds")
        col.prop(settings, "style_source")
        if settings.style_source == 'PRESET':
            col.prop(settings, "style", text="Preset")
        else:
            col.prop(settings, "seed")
            col.prop(settings, "amplitude")
        box.operator(bake_ops.COURTSIDE_OT_bake_synthesis.bl_idname, icon='RENDER_ANIMATION')

        row = layout.row(align=True)
        row.operator(bake_ops.COURTSIDE_OT_bake_recording.bl_idname, icon='REC')
        row.operator(bake_ops.COURTSIDE_OT_bake_clip.bl_idname, icon='ACTION')

        if armature is not None:
            strips = baked_strips(armature)
            if strips:
                col = layout.column(align=True)
                col.label(text=f"{TRACK} track: {len(strips)} take(s)", icon='NLA')
                for strip in strips:
                    col.label(text=f"{strip.name}: {strip.frame_start:g}-{strip.frame_end:g}")
        row = layout.row(align=True)
        row.operator(export_ops.COURTSIDE_OT_export_usd.bl_idname, text="USD", icon='EXPORT')
        row.operator(export_ops.COURTSIDE_OT_export_exr.bl_idname, text="EXR", icon='TEXTURE')


classes = (COURTSIDE_PT_bake,)
