"""Benchmarks: ``python -m benchmarks.<name>``; see benchmarks/README.md."""
