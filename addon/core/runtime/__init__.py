"""The run-time motion engine as named stages over one per-character state (see controller.py)."""
