"""Benchmarks of rukf_ros: scripts that print figures, never tests (see benchmarks/run.py)."""
