"""Metrics: pure functions of a result Dataset (docs/results.md gives the formulas).

All window statistics use the samples with t_start <= t <= t_end (uniform sampling assumed, so
a mean over samples is the time average).
"""

from __future__ import annotations

import numpy as np
import xarray as xr


def followers(ds: xr.Dataset) -> xr.Dataset:
    """The follower robots only (the root leader has no formation errors)."""
    return ds.sel(robot=ds.robot[ds.leader >= 0])


def window(da: xr.DataArray, t_start: float = 0.0, t_end: float | None = None) -> xr.DataArray:
    return da.sel(time=slice(t_start, t_end))


def _empty(w: xr.DataArray, keep: list[str]) -> xr.DataArray:
    """NaN per kept dim: the statistic of an empty window (a run shorter than the window)."""
    return xr.DataArray(
        np.full([w.sizes[d] for d in keep], np.nan), dims=keep, coords={d: w[d] for d in keep}
    )


def rms(da: xr.DataArray, t_start: float = 0.0, t_end: float | None = None) -> xr.DataArray:
    """sqrt(mean over the window of da^2), per remaining dim (NaN for an empty window)."""
    w = window(da, t_start, t_end)
    if w.sizes["time"] == 0:
        return _empty(w, [d for d in w.dims if d != "time"])
    return np.sqrt((w**2).mean("time"))


def peak(da: xr.DataArray, t_start: float = 0.0, t_end: float | None = None) -> xr.DataArray:
    """max over the window of |da| (and over every dim but robot; NaN for an empty window)."""
    w = np.abs(window(da, t_start, t_end))
    if w.sizes["time"] == 0:
        return _empty(w, ["robot"])
    other = [d for d in w.dims if d != "robot"]
    return w.max(other)


def formation_table(ds: xr.Dataset, t_start: float = 10.0) -> xr.Dataset:
    """Per follower: RMS and max |e1|, |e2| over t >= t_start, and peak |tau| over the run."""
    f = followers(ds)
    return xr.Dataset(
        {
            "rms_e1": rms(f.e1, t_start),
            "max_e1": peak(f.e1, t_start),
            "rms_e2": rms(f.e2, t_start),
            "max_e2": peak(f.e2, t_start),
            "peak_tau": peak(f.tau),
        }
    )
