"""Benchmarks: speed and memory measurements, written to benchmarks/RESULTS.md (never timed tests)."""
