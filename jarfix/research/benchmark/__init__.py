"""Benchmark protocol: corruption of real annotations, motion capture, metrics; the synthetic example's
generator (example) and a timing helper (timing) for the scripts."""
