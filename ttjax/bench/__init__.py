"""Benchmarks behind ``ttjax bench``: each prints a table and writes a JSON record with the machine's name."""
