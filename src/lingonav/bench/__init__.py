"""Benchmark suites: each trains and evaluates a task family's baselines and writes its table."""
