"""Recorded ball trials: loading (CSV, NPZ, MAT, HDF5, Parquet), frames and units, validation, padding,
splitting, outliers. Also holds the package's example recording (``example_trials.csv``).
"""
