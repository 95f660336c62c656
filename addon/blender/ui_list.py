"""The clip library list: one row per clip."""
from __future__ import annotations

import bpy


class COURTSIDE_UL_clips(bpy.types.UIList):
    bl_idname = "COURTSIDE_UL_clips"

    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        if self.layout_type in {'DEFAULT', 'COMPACT'}:
            row = layout.row(align=True)
            row.label(text=item.name, icon='ACTION')
            row.label(text=f"{item.fps:g} fps")
            row.label(text=f"{item.frames} f")
            row.label(text=f"{item.duration:.2f} s")
            row.label(text=item.ball_source)
        else:  # GRID
            layout.alignment = 'CENTER'
            layout.label(text=item.name, icon='ACTION')


classes = (COURTSIDE_UL_clips,)
