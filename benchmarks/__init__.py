"""Benchmarks (docs/design.md#benchmarks): each writes benchmarks/results/<name>.json and prints a table."""
