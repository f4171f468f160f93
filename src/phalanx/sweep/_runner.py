"""Run a sweep on dask.distributed: one task per chunk, the client writes the store.

A LocalCluster (one single-threaded worker process per core) unless an existing scheduler's
address is given; `workers=0` runs the chunks in this process, without dask (debugging). The
client is the only writer of the store, so workers need no shared file system.
"""

from __future__ import annotations

import datetime
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._config import XLA_SINGLE_THREAD, float64, set_process_defaults
from .._errors import SweepError
from .._progress import sweep_bar
from . import _store as store
from ._execute import ChunkJob, ChunkResult, run_chunk
from ._spec import SweepPlan


class SweepRefused(SweepError):
    """The sweep cannot start (existing store, resume mismatch ...)."""


@dataclass
class SweepReport:
    n_runs: int
    done_before: int  # runs already in the store (resume)
    computed: int  # runs computed now
    failed: int  # failed or invalid runs among those computed now
    task_errors: list[str]
    seconds: float


def _metric_names(plan: SweepPlan) -> tuple[tuple[int, ...], tuple[str, ...]]:
    """Follower ids and the metrics to keep (checked against metrics.RUN_METRICS); the trace
    variables are checked against a 2-sample dummy result of the base."""
    import jax
    import jax.numpy as jnp

    from ..analysis._metrics import FORMATION_COLUMNS, RUN_METRICS
    from ..io._results import to_dataset
    from ..scenario._build import build
    from ..sim._simulate import Trajectory

    built = build(plan.base_scenario)
    shapes = jax.eval_shape(built.loop.record, jnp.asarray(0.0), built.y0)
    record = jax.tree.map(lambda s: np.zeros((2, *s.shape), s.dtype), shapes)
    traj = Trajectory(np.array([0.0, built.t_final]), record, None, 0, 0)
    wanted = tuple(plan.spec.metrics) if plan.spec.metrics is not None else FORMATION_COLUMNS
    unknown = [m for m in wanted if m not in RUN_METRICS]
    if unknown:
        raise SweepRefused(
            f"{plan.source}: metrics: unknown metric(s) {', '.join(unknown)}; "
            f"available: {', '.join(RUN_METRICS)}"
        )
    ds_vars = set(to_dataset(built, traj).data_vars)
    if plan.spec.traces is not None:
        bad = [v for v in plan.spec.traces.vars if v not in ds_vars]
        if bad:
            raise SweepRefused(
                f"{plan.source}: traces.vars: unknown variable(s) {', '.join(bad)} "
                "(see docs/results.md)"
            )
    return built.follower_ids, wanted


def store_attrs(plan: SweepPlan, follower_ids, metrics) -> dict:
    from .. import __version__
    from ..io._results import git_commit

    spec = plan.spec
    return {
        "name": spec.name,
        "description": spec.description,
        "sweep_file": plan.text,
        "sweep_source": plan.source,
        "fingerprint": plan.fingerprint(),
        "base_scenario": plan.base_toml,
        "seed": spec.seed,
        "samples": spec.samples,
        "paired": spec.paired,
        "n_runs": plan.n_runs,
        "chunk_size": spec.chunk_size,
        "batch_width": spec.batch_width,
        "grid_keys": list(plan.grid_keys),
        "cell_labels": [plan.cell_label(c) for c in range(len(plan.cells))],
        "metrics": list(metrics),
        "metrics_t_start": spec.metrics_t_start,
        "follower_ids": [int(f) for f in follower_ids],
        "phalanx_version": __version__,
        "git_commit": git_commit(),
        "dependencies": store.dependency_versions(),
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }


def _check_resume(out: Path, plan: SweepPlan, attrs_new: dict) -> dict:
    old = store.read_attrs(out)
    problems = []
    if old.get("fingerprint") != attrs_new["fingerprint"]:
        problems.append(
            "the sweep file or its resolved base scenario differs from the one the store was "
            "started with"
        )
    for key in ("phalanx_version", "git_commit"):
        if old.get(key) != attrs_new[key]:
            problems.append(
                f"{key} is {attrs_new[key]!r}, the store was written by {old.get(key)!r}"
            )
    if problems:
        raise SweepRefused(
            f"cannot resume {str(out)!r}: "
            + "; ".join(problems)
            + " (start a new sweep with another --out)"
        )
    return old


def _plugins() -> tuple:
    """The kinds this process registered itself, for workers that start without them."""
    from .. import _registry

    return tuple(
        (what, k.name, k.implementation, k.options, k.build)
        for what in ("controllers", "plants", "signals")
        for k in getattr(_registry, what).registered_here()
    )


def jobs_for(plan: SweepPlan, chunks, follower_ids, metrics) -> list[ChunkJob]:
    spec = plan.spec
    tr = spec.traces
    plugins = _plugins()
    out = []
    for c in chunks:
        runs = tuple(plan.chunk_runs(c))
        out.append(
            ChunkJob(
                chunk=c,
                runs=runs,
                cells=tuple(plan.cell_of(r) for r in runs),
                overrides=tuple(tuple(plan.overrides(r)) for r in runs),
                base_toml=plan.base_toml,
                follower_ids=tuple(follower_ids),
                metrics=tuple(metrics),
                metrics_t_start=spec.metrics_t_start,
                trace_vars=tuple(tr.vars) if tr else (),
                trace_rate=tr.rate if tr else 0.0,
                full_series=frozenset(spec.full_series),
                full_series_failed=spec.full_series_failed,
                batch_width=spec.batch_width,
                plugins=plugins,
            )
        )
    return out


@float64
def run_sweep(
    plan: SweepPlan,
    out: str | os.PathLike,
    *,
    resume: bool = False,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool | Callable[[ChunkResult], None] = False,
) -> SweepReport:
    """Compute every run of `plan` that the store `out` does not hold yet, on a dask
    LocalCluster (one single-threaded worker process per core, or `workers`), on an existing
    cluster (`scheduler`, its address) or in this process (`workers=0`). Every chunk is written
    to the Zarr store as it completes; `resume` continues an interrupted sweep (refused if the
    sweep file, its base scenario or phalanx changed). `progress=True` shows a bar on stderr; a
    function is called with each chunk's result instead."""
    t0 = time.perf_counter()
    out = Path(out)
    follower_ids, metrics = _metric_names(plan)
    attrs = store_attrs(plan, follower_ids, metrics)
    _open_store(out, plan, attrs, resume)
    done = store.completed_chunks(out)
    pending = [c for c in range(plan.n_chunks) if c not in done]
    done_runs = sum(len(plan.chunk_runs(c)) for c in done)
    jobs = jobs_for(plan, pending, follower_ids, metrics)
    computed = failed = 0
    errors: list[str] = []
    with sweep_bar(plan.spec.name, progress) as (on_start, on_chunk):
        on_start(plan.n_runs, done_runs)

        def accept(res: ChunkResult) -> None:
            nonlocal computed, failed
            store.write_chunk(out, res.chunk, res.data, res.full)
            computed += res.data.sizes["run"]
            failed += int(np.sum(res.data.status.values != "ok"))
            on_chunk(res)

        if workers == 0 and scheduler is None:
            set_process_defaults()
            for job in jobs:
                accept(run_chunk(job))
        elif jobs:
            _run_dask(jobs, accept, errors, scheduler, workers)
    return SweepReport(plan.n_runs, done_runs, computed, failed, errors, time.perf_counter() - t0)


def _open_store(out: Path, plan: SweepPlan, attrs: dict, resume: bool) -> None:
    """Create the store, or check that an existing one is this sweep's and may be resumed."""
    if store.is_store(out):
        if not resume:
            raise SweepRefused(
                f"{str(out)!r} already holds a sweep store; add --resume to continue it, or "
                "choose another --out"
            )
        _check_resume(out, plan, attrs)
        store.clean_partial(out)
    else:
        if out.exists() and any(out.iterdir()):
            raise SweepRefused(
                f"{str(out)!r} exists and is not a sweep store; choose another --out"
            )
        store.create(out, attrs)


def _run_dask(jobs, accept, errors, scheduler, workers) -> None:
    import logging

    from dask.distributed import Client, LocalCluster, as_completed

    logging.getLogger("distributed").setLevel(logging.ERROR)
    cluster = None
    if scheduler is None:
        # Workers are spawned with this environment: one XLA thread each.
        os.environ["XLA_FLAGS"] = XLA_SINGLE_THREAD
        n = workers or os.cpu_count() or 1
        cluster = LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
            silence_logs=logging.ERROR,
        )  # fmt: skip
        client = Client(cluster)
    else:
        client = Client(scheduler, timeout="20s")
    try:
        futures = [
            client.submit(run_chunk, job, key=f"phalanx-chunk-{job.chunk}-{id(job)}", pure=False)
            for job in jobs
        ]
        for fut in as_completed(futures):
            try:
                res = fut.result()
            except Exception as exc:  # a task that crashed: its chunk stays missing (resume)
                errors.append(f"{fut.key}: {type(exc).__name__}: {exc}")
                continue
            accept(res)
            fut.release()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
