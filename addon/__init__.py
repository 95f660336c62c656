"""Courtside: a Blender extension for basketball animation with a Local Motion Phases controller.

This package is the extension itself (what the zip installs). `core` is pure numpy and imports
anywhere; only `blender` touches `bpy`, and it is imported lazily from `register()` so that the
command line and the trainer can use `core` without Blender.
"""

def register():
    from . import blender

    blender.register()


def unregister():
    from . import blender

    blender.unregister()
