"""Property groups, panels, UI lists, key maps and the add-on preferences."""
