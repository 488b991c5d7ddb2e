"""Benchmark protocol: corruption of real annotations, motion capture, metrics."""
