"""Benchmarks (SPEC §I): each writes benchmarks/results/<name>.json and prints a table."""
