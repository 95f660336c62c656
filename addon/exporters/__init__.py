"""Exporters (layer 2: talk to one outside library each, and to `core`; never to bpy).

    usd_skel     Takes -> USD (UsdSkel Skeleton + one SkelAnimation per take in a variant set),
                 with an independent read-back through UsdSkel and USD's validation framework
    exr_texture  a Take -> an EXR bone texture (rows = frames, columns = bones) and back

`pxr` and `OpenEXR` are imported only when a function runs, so importing this package costs
nothing and works where one of them is missing (Blender has pxr but no OpenEXR module).
Formats: docs/export.md.
"""
from .exr_texture import BoneTexture, read_bone_texture, write_bone_texture
from .usd_skel import (ValidationReport, read_usd_world_positions, usd_names, usd_validation_report,
                       validate_usd, write_usd)

__all__ = ["write_usd", "read_usd_world_positions", "validate_usd", "usd_validation_report", "ValidationReport",
           "usd_names", "write_bone_texture", "read_bone_texture", "BoneTexture"]
