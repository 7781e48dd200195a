"""Benchmarks, each run as a module: `python -m bench.<name>` (bench/README.md)."""
