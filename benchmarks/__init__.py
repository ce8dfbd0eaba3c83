"""Benchmarks: speed and memory measurements for benchmarks/RESULTS.md (never timed tests)."""
