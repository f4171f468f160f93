"""Replay one run of a sweep store: its scenario is the stored resolved base plus the run's
stored overrides; it is simulated on the same code path as in the sweep (`simulate_batch`, or
`simulate_sampled_batch` for a sampled-data run, with the store's batch width, padded), so its
metrics equal the stored ones bit for bit."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from .._config import float64
from . import _store as store


@dataclass
class Replay:
    run: int
    dataset: xr.Dataset  # the full result (result.nc layout)
    scenario_toml: str
    overrides: list[str]
    identical: bool
    mismatches: list[str]  # metric names (and status) that differ from the store
    stored_status: str
    stored_error: str


@float64
def replay(path: str | os.PathLike, run: int) -> Replay:
    """Re-simulate run `run` of a sweep store with its full time series, on the sweep's code
    path (its batch width), and compare its metrics with the stored ones bit for bit."""
    path = Path(path)
    from ..analysis._metrics import run_metrics
    from ..io._results import to_dataset
    from ..scenario._build import build
    from ..scenario._load import scenario_to_toml
    from ._execute import simulate_part
    from ._spec import scenario_from

    attrs = store.read_attrs(path)
    runs = store.open_runs(path)
    if run not in runs.run.values:
        n = attrs.get("n_runs", "?")
        raise store.StoreError(
            f"run {run} is not in {str(path)!r} (runs 0..{int(n) - 1}; "
            f"{runs.sizes['run']} completed)"
        )
    row = runs.sel(run=run)
    if str(row.status.values) == "invalid":  # as the sweep found it: no scenario to simulate
        raise store.StoreError(
            f"run {run} of {str(path)!r} is stored as invalid, so there is nothing to replay: "
            f"{row.error.values}"
        )
    overrides = [str(o) for o in row.overrides.values]
    try:
        scn = scenario_from(attrs["base_scenario"], overrides, f"run {run}")
        b = build(scn)
    except ValueError as exc:  # the sweep stored it as valid: this phalanx builds otherwise
        raise store.StoreError(f"run {run} of {str(path)!r} no longer builds: {exc}") from None
    # a store written before sampled runs were batched ran each alone: width 1
    sampled_width = int(attrs.get("sampled_batch_width", 1))
    traj = simulate_part([b], int(attrs["batch_width"]), sampled_width)[0]
    ds = to_dataset(b, traj)
    t_start = attrs.get("metrics_t_start")  # None: the run's own window
    table = run_metrics(ds, tuple(attrs["metrics"]), t_start=t_start)
    followers = [int(f) for f in runs.follower.values]
    mismatches = []
    for m in attrs["metrics"]:
        new = table[m].sel(robot=followers).values
        if not np.array_equal(store.bits(new), store.bits(row[m].values)):
            mismatches.append(m)
    status = "ok" if traj.failure is None else "failed"
    if status != str(row.status.values):
        mismatches.append("status")
    return Replay(
        run=run, dataset=ds, scenario_toml=scenario_to_toml(scn), overrides=overrides,
        identical=not mismatches, mismatches=mismatches,
        stored_status=str(row.status.values), stored_error=str(row.error.values),
    )  # fmt: skip
