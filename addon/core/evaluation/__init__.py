"""Motion-quality evaluation (numpy only): the metric maths (`metrics`), a motion's quality
measures on one common representation for mocap and synthesis (`motion`), and the harness that
runs a bundle over presets x styles x seeds against held-out mocap (`harness`). docs/evaluation.md
defines every number; `courtside evaluate` writes the report."""
