"""Benchmarks: each module prints its figures as ``NAME: VALUE UNIT`` lines."""
