"""Work on Blender data in steps a caller drives: the clip import, the analysis, live and training
sessions, baking, offline synthesis, the contact sheet. No operators, no UI."""
