"""Gain sweeps and robust tuning: grids of scenario overrides run as tasks on Dask distributed."""
