"""Helpers on trajectories: the frame grid, gap filling, running medians, Savitzky-Golay,
scipy's banded solver and erf; gradient-boosted trees evaluated in numpy."""
