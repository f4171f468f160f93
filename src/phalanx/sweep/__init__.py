"""Monte Carlo and parameter sweeps: sweep files, a dask runner, a Zarr store, replay, summary.

docs/sweeps.md describes the file format, the store layout and the measured throughput.

Internal: the public API is `phalanx` itself (phalanx/__init__.py)."""
