"""Run one chunk of a sweep (one dask task): build each run's scenario, batch runs that share a
structure, simulate with `sim._batch.simulate_batch` (the continuous engine) or
`sim._sampled_batch.simulate_sampled_batch` (sampled-data runs; a body stepped on the host, such
as MuJoCo's, runs alone), reduce to metrics and decimated traces.

Everything here is a pure function of its arguments (the resolved base scenario, the runs'
overrides, what to keep), so a chunk gives the same bits on any worker, in any order.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import xarray as xr

from .._config import float64, set_process_defaults

if TYPE_CHECKING:
    from ..scenario._build import BuiltScenario


@dataclass(frozen=True)
class ChunkJob:
    """What a worker needs for one chunk (small and picklable)."""

    chunk: int
    runs: tuple[int, ...]
    overrides: tuple[tuple[str, ...], ...]
    base_toml: str
    follower_ids: tuple[int, ...]
    metrics: tuple[str, ...]
    metrics_t_start: float | None  # None: each run's own window
    trace_vars: tuple[str, ...] = ()
    trace_rate: float = 0.0
    trace_t_final: float = 0.0  # the store's trace axis: [0, the longest run of the sweep]
    full_series: frozenset[int] = field(default_factory=frozenset)
    full_series_failed: bool = False
    batch_width: int = 1
    sampled_batch_width: int = 1  # lanes of a batch of sampled-data runs (SweepPlan.sampled_width)
    plugins: tuple = ()  # (registry, kind, implementation, options, build) registered here


@dataclass
class ChunkResult:
    chunk: int
    data: xr.Dataset  # dim run (+ follower, trace_time): status, error, num_steps, metrics
    full: dict[int, xr.Dataset]  # run -> full result dataset (result.nc layout)
    seconds: float


def _ensure_worker_setup(plugins: tuple = ()) -> None:
    """On a worker: XLA single threaded (if JAX is not initialised yet), the compilation cache,
    and the kinds the sweep's own process registered (a worker starts without them; installed
    plug-ins load by entry point there as anywhere)."""
    set_process_defaults()
    from .. import _registry
    from .._config import enable_compilation_cache

    enable_compilation_cache()
    for what, name, implementation, options, build in plugins:
        registry = getattr(_registry, what)
        if registry.get(name) is None:
            registry.register(name, implementation, options, build)


def trace_times(t_final: float, rate: float) -> np.ndarray:
    n = int(np.floor(t_final * rate + 1e-9))
    return np.arange(n + 1) / rate


@dataclass
class _Collected:
    """What a chunk keeps of its runs, filled run by run (row k = the chunk's k-th run)."""

    job: ChunkJob
    status: list[str]
    error: list[str]
    metrics: dict[str, np.ndarray]  # (runs, followers) each
    steps: np.ndarray
    trace_t: np.ndarray | None = None
    traces: dict[str, np.ndarray] = field(default_factory=dict)  # (runs, trace_time, followers)
    full: dict[int, xr.Dataset] = field(default_factory=dict)

    @classmethod
    def empty(cls, job: ChunkJob) -> _Collected:
        n, n_f = len(job.runs), len(job.follower_ids)
        return cls(
            job=job,
            status=["ok"] * n,
            error=[""] * n,
            metrics={m: np.full((n, n_f), np.nan) for m in job.metrics},
            steps=np.zeros(n, np.int64),
        )

    def start_traces(self) -> None:
        job = self.job
        if job.trace_vars:
            self.trace_t = trace_times(job.trace_t_final, job.trace_rate)
            shape = (len(job.runs), len(self.trace_t), len(job.follower_ids))
            self.traces = {v: np.full(shape, np.nan) for v in job.trace_vars}

    def keep(self, k: int, built, traj) -> None:
        """Run k's metrics, step count, status, traces and (if asked) full result."""
        from ..analysis._metrics import run_metrics
        from ..io._results import to_dataset

        job = self.job
        ds = to_dataset(built, traj)
        table = run_metrics(ds, job.metrics, t_start=job.metrics_t_start)
        order = [list(table.robot.values).index(r) for r in job.follower_ids]
        for m in job.metrics:
            self.metrics[m][k] = np.asarray(table[m].values)[order]
        self.steps[k] = traj.num_steps
        if traj.failure is not None:
            self.status[k], self.error[k] = "failed", traj.failure.message(built.robot_ids)
        if self.trace_t is not None:
            idx = np.rint(ds.time.values * job.trace_rate)
            on_grid = np.abs(ds.time.values * job.trace_rate - idx) < 1e-6
            pos = idx[on_grid].astype(int)
            pos_ok = pos < len(self.trace_t)
            for v in job.trace_vars:
                vals = ds[v].sel(robot=list(job.follower_ids)).values[on_grid]
                self.traces[v][k, pos[pos_ok]] = vals[pos_ok]
        run = job.runs[k]
        if run in job.full_series or (job.full_series_failed and self.status[k] != "ok"):
            self.full[run] = ds

    def dataset(self) -> xr.Dataset:
        job = self.job
        data: dict[str, tuple[tuple[str, ...], np.ndarray]] = {
            "status": (("run",), np.array(self.status, dtype="U8")),
            "error": (("run",), np.array(self.error, dtype=object).astype(str)),
            "num_steps": (("run",), self.steps),
        }
        for m in job.metrics:
            data[m] = (("run", "follower"), self.metrics[m])
        coords = {"run": np.array(job.runs, np.int64), "follower": np.array(job.follower_ids)}
        if self.trace_t is not None:
            coords["trace_time"] = self.trace_t
            for v in job.trace_vars:
                data[f"trace_{v}"] = (("run", "trace_time", "follower"), self.traces[v])
        return xr.Dataset(data, coords=coords)


def _build_runs(job: ChunkJob, kept: _Collected) -> dict[int, BuiltScenario]:
    """Each run's built scenario; a run that does not validate is kept as "invalid"."""
    from .._errors import ScenarioError
    from ..scenario._build import build
    from ._spec import scenario_from

    builts: dict[int, BuiltScenario] = {}
    for k, (run, ovr) in enumerate(zip(job.runs, job.overrides, strict=True)):
        try:
            builts[k] = build(scenario_from(job.base_toml, list(ovr), f"run {run}"))
        except ScenarioError as exc:
            kept.status[k], kept.error[k] = "invalid", exc.render().replace("\n", "; ")
        except ValueError as exc:
            kept.status[k], kept.error[k] = "invalid", f"run {run}: {exc}"
    return builts


def _batches(builts: dict[int, BuiltScenario], width: int, sampled_width: int = 1
             ) -> list[list[int]]:  # fmt: skip
    """Runs of one structure (one compiled program) in batches of `width` lanes (sampled-data
    runs: `sampled_width`); a run with a body stepped on the host (MuJoCo) alone."""
    from ..sim._batch import structure_key
    from ..sim._sampled_batch import batchable_sampled, sampled_structure_key

    groups: dict[str, list[int]] = {}
    for k, b in builts.items():
        if b.sampled is not None:
            assert b.hardware is not None  # a sampled run has its hardware
            if not batchable_sampled(b.loop):  # its worlds step one state at a time
                groups[f"host {k}"] = [k]
                continue
            key = "sampled " + sampled_structure_key(
                b.loop, b.hardware, b.y0, b.t_final, b.sample_rate, b.sampled, b.guards
            )
        else:
            key = structure_key(b.loop, b.y0, b.t_final, b.sample_rate, b.settings, b.guards)
        groups.setdefault(key, []).append(k)
    out = []
    for key, members in groups.items():
        w = sampled_width if key.startswith("sampled ") else width
        out += [members[j : j + w] for j in range(0, len(members), w)]
    return out


def simulate_part(part: list[BuiltScenario], width: int, sampled_width: int = 1) -> list:
    """The trajectories of runs of one batch (`_batches`): vmapped lanes of the continuous
    engine (`width` lanes), vmapped lanes of the sampled-data engine (`sampled_width`), or one
    sampled-data run whose bodies step on the host."""
    from .._simulation import run_trajectory
    from ..sim._batch import simulate_batch
    from ..sim._sampled_batch import batchable_sampled, simulate_sampled_batch

    b0 = part[0]
    if b0.sampled is not None:
        assert b0.hardware is not None  # a sampled run has its hardware
        if not batchable_sampled(b0.loop):
            return [run_trajectory(b) for b in part]
        hws = [b.hardware for b in part if b.hardware is not None]
        return simulate_sampled_batch(
            [b.loop for b in part], hws, [b.y0 for b in part], b0.t_final, b0.sample_rate,
            b0.sampled, [b.guards for b in part], width=sampled_width,
        )  # fmt: skip
    return simulate_batch(
        [b.loop for b in part], [b.y0 for b in part], b0.t_final, b0.sample_rate, b0.settings,
        b0.guards, width=width,
    )  # fmt: skip


@float64
def run_chunk(job: ChunkJob) -> ChunkResult:
    """Build, simulate (batched by structure) and reduce every run of one chunk."""
    from ..io._interrupt import received

    _ensure_worker_setup(job.plugins)
    t_start = time.perf_counter()
    kept = _Collected.empty(job)
    builts = _build_runs(job, kept)
    kept.start_traces()
    for part in _batches(builts, job.batch_width, job.sampled_batch_width):
        try:
            trajs = simulate_part(
                [builts[k] for k in part], job.batch_width, job.sampled_batch_width
            )
        except Exception as exc:  # an engine error must not stop the sweep
            if received() is not None:  # a signal that surfaced as another error (in a
                raise KeyboardInterrupt from exc  # compile): stop, never store it as data
            for k in part:
                kept.status[k] = "failed"
                kept.error[k] = f"engine error: {type(exc).__name__}: {exc}"
            continue
        for k, traj in zip(part, trajs, strict=True):
            kept.keep(k, builts[k], traj)
    return ChunkResult(job.chunk, kept.dataset(), kept.full, time.perf_counter() - t_start)
