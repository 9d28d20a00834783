"""Robustness studies at scale (`fivebar sweep`, docs/sweep.md): a base scenario, distributions over any
scenario key and random paths through the Type 2 locus, N headless runs on Dask distributed into a
resumable Parquet table, and a report."""
