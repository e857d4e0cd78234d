"""Experiments: sweeps of closed-loop simulations over conditions (TOML configs, chunked and resumable
runs, Parquet results, summaries with Wilson intervals, plots). The packaged default sweep is
``default_sweep.toml``.
"""
