"""Benchmarks: side-by-side scripts, suites of runs kept as committed results, and the report that
writes benchmarks/README.md from them (``python -m benchmarks``)."""
