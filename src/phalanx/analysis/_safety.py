"""Safety metrics: pure functions of a result Dataset with clearances (a run with obstacles,
radii or a safety filter; docs/safety.md). Over the whole run: a collision lasts anywhere."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pandas as pd
import xarray as xr

from .._errors import ResultError

SAFETY_COLUMNS = {
    "min_distance": "m",  # the least clearance (gap minus radii) to any robot or obstacle
    "collisions": "1",  # contacts begun (clearance falling below 0)
    "time_unsafe": "s",  # time in contact
    "filter_effort": "N m",  # time mean of |tau - tau_nominal| (NaN: no filter)
    "link_breaks": "1",  # times the incoming link went out of range (NaN: no link range)
    "time_out_of_range": "s",  # time out of range (NaN: no link range)
}


class Collision(NamedTuple):
    """One contact: robot `robot` touched `other` (a robot id, or "obstacle k") from `start`
    to `end` [s] (end: the last sample in contact), at worst `depth` [m] deep."""

    robot: int
    other: str
    start: float
    end: float
    depth: float


def _require(ds: xr.Dataset, or_range: bool = False) -> None:
    if "clearance_robots" in ds.data_vars or (or_range and "out_of_range" in ds.data_vars):
        return
    raise ResultError(
        "this result has no clearances: a run records them when its scenario has "
        "[[obstacles]], a robot radius or [safety] (docs/safety.md)"
        + (", and link ranges with [network] range" if or_range else "")
    )


def clearance(ds: xr.Dataset) -> xr.DataArray:
    """(time, robot) the least of the gaps to the nearest robot and the nearest obstacle [m]."""
    _require(ds)
    gap = ds.clearance_robots
    if "clearance_obstacles" in ds.data_vars:
        gap = np.fmin(gap, ds.clearance_obstacles)
    return gap


def _spans(flags: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) sample index of each run of True."""
    padded = np.concatenate([[False], flags, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(int)))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def collisions(ds: xr.Dataset) -> list[Collision]:
    """Every contact of the run, robot by robot and in time order (a robot-robot contact is
    listed for both robots)."""
    _require(ds)
    t = ds.time.values
    out: list[Collision] = []
    for rid in ds.robot.values:
        parts = [("robot", ds.clearance_robots.sel(robot=rid).values,
                  ds.nearest_robot.sel(robot=rid).values)]  # fmt: skip
        if "clearance_obstacles" in ds.data_vars:
            parts.append(("obstacle", ds.clearance_obstacles.sel(robot=rid).values,
                          ds.nearest_obstacle.sel(robot=rid).values))  # fmt: skip
        for what, gap, nearest in parts:
            for a, b in _spans(np.nan_to_num(gap, nan=np.inf) < 0.0):
                k = a + int(np.argmin(gap[a : b + 1]))
                other = f"{int(nearest[k])}" if what == "robot" else f"obstacle {int(nearest[k])}"
                out.append(Collision(int(rid), other, float(t[a]), float(t[b]), float(-gap[k])))
    return sorted(out, key=lambda c: (c.robot, c.start))


def safety_metrics(ds: xr.Dataset) -> pd.DataFrame:
    """Per robot over the whole run: min_distance, collisions, time_unsafe, filter_effort,
    link_breaks, time_out_of_range (SAFETY_COLUMNS; docs/results.md); NaN where the run has
    no such record. `df.attrs["units"]` per column."""
    _require(ds, or_range=True)
    t = ds.time.values
    dt = np.diff(t, append=t[-1]) if t.size > 1 else np.zeros_like(t)
    has_gap = "clearance_robots" in ds.data_vars
    gap = clearance(ds) if has_gap else None
    events = collisions(ds) if has_gap else []
    rows = {}
    for rid in ds.robot.values:
        row = dict.fromkeys(SAFETY_COLUMNS, np.nan)
        if gap is not None:
            g = gap.sel(robot=rid).values
            finite = g[np.isfinite(g)]
            row["min_distance"] = float(finite.min()) if finite.size else np.inf
            row["collisions"] = sum(1 for c in events if c.robot == rid)
            row["time_unsafe"] = float(np.sum(dt[np.nan_to_num(g, nan=np.inf) < 0.0]))
        if "filter_effort" in ds.data_vars:
            e = ds.filter_effort.sel(robot=rid).values
            row["filter_effort"] = float(np.nanmean(e)) if np.any(np.isfinite(e)) else np.nan
        if "out_of_range" in ds.data_vars and int(ds.leader.sel(robot=rid)) >= 0:
            out = np.nan_to_num(ds.out_of_range.sel(robot=rid).values) > 0.5
            row["link_breaks"] = len(_spans(out))
            row["time_out_of_range"] = float(np.sum(dt[out]))
        rows[int(rid)] = row
    df = pd.DataFrame.from_dict(rows, orient="index")[list(SAFETY_COLUMNS)]
    df.index.name = "robot"
    df.attrs["units"] = dict(SAFETY_COLUMNS)
    return df
