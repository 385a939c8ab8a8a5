"""ukgen benchmarks (run with ``python bench/run.py [--quick]``; see docs/performance.md)."""
