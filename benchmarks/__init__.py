"""taskctl's benchmark suite: `make bench` (python -m benchmarks.run)."""
