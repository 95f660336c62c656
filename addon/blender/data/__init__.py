"""Blender data <-> core arrays: Actions and channelbags, the armature sampler, ball objects, the clip
library, baked takes, the network and the preferences read back. No operators, no UI."""
