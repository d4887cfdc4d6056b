"""Sweeps and tuning of cfc experiments: many runs on this machine or a Dask cluster."""
