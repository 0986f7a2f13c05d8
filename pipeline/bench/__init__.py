"""Benchmarks: each compares our code against a reference in the same run and prints JSON."""
