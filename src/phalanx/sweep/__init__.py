"""Monte Carlo and parameter sweeps: sweep files, a dask runner, a Zarr store, replay, summary.

docs/sweeps.md describes the file format, the store layout and the measured throughput.
"""

from .spec import SweepError, SweepPlan, SweepSpec, load_sweep

__all__ = ["SweepError", "SweepPlan", "SweepSpec", "load_sweep"]
