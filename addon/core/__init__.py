"""The motion engine: pure numpy, no bpy. Shared by the add-on, the command line and training."""
