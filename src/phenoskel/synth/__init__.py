"""Procedural scenes with exact ground truth: grapevine rows (vines) and the slider rig (rig)."""
