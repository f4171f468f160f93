"""Run one chunk of a sweep (one dask task): build each run's scenario, batch runs that share a
structure, simulate with `sim.batch.simulate_batch`, reduce to metrics and decimated traces.

Everything here is a pure function of its arguments (the resolved base scenario, the runs'
overrides, what to keep), so a chunk gives the same bits on any worker, in any order.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from .._config import set_process_defaults


@dataclass(frozen=True)
class ChunkJob:
    """What a worker needs for one chunk (small and picklable)."""

    chunk: int
    runs: tuple[int, ...]
    cells: tuple[int, ...]
    overrides: tuple[tuple[str, ...], ...]
    base_toml: str
    follower_ids: tuple[int, ...]
    metrics: tuple[str, ...]
    metrics_t_start: float
    trace_vars: tuple[str, ...] = ()
    trace_rate: float = 0.0
    full_series: frozenset[int] = field(default_factory=frozenset)
    full_series_failed: bool = False
    batch_width: int = 1


@dataclass
class ChunkResult:
    chunk: int
    data: xr.Dataset  # dim run (+ follower, trace_time)
    full: dict[int, xr.Dataset]  # run -> full result dataset (result.nc layout)
    seconds: float


def _ensure_worker_setup() -> None:
    """On a worker: XLA single threaded (if JAX is not initialised yet), float64, the cache."""
    set_process_defaults()
    import phalanx

    phalanx.enable_compilation_cache()


def trace_times(t_final: float, rate: float) -> np.ndarray:
    n = int(np.floor(t_final * rate + 1e-9))
    return np.arange(n + 1) / rate


def run_chunk(job: ChunkJob) -> ChunkResult:
    _ensure_worker_setup()
    from ..analysis._metrics import run_metrics
    from ..io._results import to_dataset
    from ..scenario._build import build
    from ..scenario._load import ScenarioError
    from ..sim._batch import simulate_batch, structure_key
    from ._spec import scenario_from

    t_start = time.perf_counter()
    n, n_f = len(job.runs), len(job.follower_ids)
    status = ["ok"] * n
    error = [""] * n
    metrics = {m: np.full((n, n_f), np.nan) for m in job.metrics}
    steps = np.zeros(n, np.int64)
    builts: dict[int, object] = {}
    for k, (run, ovr) in enumerate(zip(job.runs, job.overrides, strict=True)):
        try:
            builts[k] = build(scenario_from(job.base_toml, list(ovr), f"run {run}"))
        except ScenarioError as exc:
            status[k], error[k] = "invalid", exc.render().replace("\n", "; ")
        except ValueError as exc:
            status[k], error[k] = "invalid", f"run {run}: {exc}"
    groups: dict[str, list[int]] = {}
    for k, b in builts.items():
        key = structure_key(b.loop, b.y0, b.t_final, b.sample_rate, b.settings, b.guards)
        groups.setdefault(key, []).append(k)
    tt = None
    if job.trace_vars:
        t_final = max((b.t_final for b in builts.values()), default=0.0)
        tt = trace_times(t_final, job.trace_rate)
        traces = {v: np.full((n, len(tt), n_f), np.nan) for v in job.trace_vars}
    full: dict[int, xr.Dataset] = {}
    for members in groups.values():
        w = job.batch_width
        for j in range(0, len(members), w):
            part = members[j : j + w]
            b0 = builts[part[0]]
            try:
                trajs = simulate_batch(
                    [builts[k].loop for k in part], [builts[k].y0 for k in part],
                    b0.t_final, b0.sample_rate, b0.settings, b0.guards, width=w,
                )  # fmt: skip
            except Exception as exc:  # an engine error must not stop the sweep
                for k in part:
                    status[k], error[k] = "failed", f"engine error: {type(exc).__name__}: {exc}"
                continue
            for k, traj in zip(part, trajs, strict=True):
                b = builts[k]
                ds = to_dataset(b, traj)
                table = run_metrics(ds, job.metrics, t_start=job.metrics_t_start)
                order = [list(table.robot.values).index(r) for r in job.follower_ids]
                for m in job.metrics:
                    metrics[m][k] = np.asarray(table[m].values)[order]
                steps[k] = traj.num_steps
                if traj.failure is not None:
                    status[k], error[k] = "failed", traj.failure.message(b.robot_ids)
                if tt is not None:
                    idx = np.rint(ds.time.values * job.trace_rate)
                    on_grid = np.abs(ds.time.values * job.trace_rate - idx) < 1e-6
                    pos = idx[on_grid].astype(int)
                    pos_ok = pos < len(tt)
                    for v in job.trace_vars:
                        vals = ds[v].sel(robot=list(job.follower_ids)).values[on_grid]
                        traces[v][k, pos[pos_ok]] = vals[pos_ok]
                run = job.runs[k]
                if run in job.full_series or (job.full_series_failed and status[k] != "ok"):
                    full[run] = ds
    data = {
        "status": (("run",), np.array(status, dtype="U8")),
        "error": (("run",), np.array(error, dtype=object).astype(str)),
        "overrides": (("run",), np.array([json.dumps(list(o)) for o in job.overrides]).astype(str)),
        "cell": (("run",), np.array(job.cells, np.int64)),
        "num_steps": (("run",), steps),
    }
    for m in job.metrics:
        data[m] = (("run", "follower"), metrics[m])
    coords = {"run": np.array(job.runs, np.int64), "follower": np.array(job.follower_ids)}
    if tt is not None:
        coords["trace_time"] = tt
        for v in job.trace_vars:
            data[f"trace_{v}"] = (("run", "trace_time", "follower"), traces[v])
    ds_out = xr.Dataset(data, coords=coords)
    return ChunkResult(job.chunk, ds_out, full, time.perf_counter() - t_start)
