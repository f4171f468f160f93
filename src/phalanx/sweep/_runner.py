"""Run a sweep on dask.distributed: one task per chunk, the client writes the store.

A LocalCluster (one single-threaded worker process per core) unless an existing scheduler's
address is given; `workers=0` runs the chunks in this process, without dask (debugging). The
client is the only writer of the store, so workers need no shared file system, and it holds
the store's lock for the whole sweep, so two processes never write one store. A task that
raises (or whose worker dies) is retried by dask (`TASK_RETRIES`) before its chunk is reported
missing; `--resume` computes it later.
"""

from __future__ import annotations

import contextlib
import datetime
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._config import XLA_SINGLE_THREAD, float64, set_process_defaults
from .._errors import StoreError, SweepError
from .._progress import sweep_bar
from . import _manifest as manifest
from . import _store as store
from ._execute import ChunkJob, ChunkResult, run_chunk, trace_times
from ._spec import SweepPlan, outputs_of

TASK_RETRIES = 2  # dask retries of a chunk whose task raised, before it is reported missing

# The dry run's cost model: seconds of one core per simulated second and follower. A secure
# run of paper-sine (4 followers, 80 s) costs ~2.8 s of one core in a 2-worker sweep (docs/
# sweeps.md, Measurements); the cost of a step grows linearly with the followers.
CORE_SECONDS_PER_FOLLOWER_SECOND = 2.8 / (80.0 * 4)
COST_MODEL = (
    "cost model: 8.75 ms of one core per simulated second and follower, the secure "
    "controller on paper-sine measured in a 2-worker sweep (docs/sweeps.md); the other "
    "controllers ran faster, compilation (~5 s per worker and structure, less from the cache) "
    "is not included"
)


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
    repaired: list[str] = field(default_factory=list)  # damage found on resume, and mended


@dataclass(frozen=True)
class SweepEstimate:
    """What `run_sweep` would do (`phalanx sweep --dry-run`); nothing is written."""

    n_cells: int
    samples: int
    n_runs: int
    n_chunks: int
    done_runs: int  # already in the store (resume)
    to_compute: int
    workers: int | None  # None: an existing cluster of unknown size
    core_seconds: float  # of the runs to compute, by COST_MODEL
    wall_seconds: float | None  # core_seconds / workers
    store_state: str  # "new", "resume", ...
    model: str = COST_MODEL


def store_attrs(plan: SweepPlan, follower_ids, metrics) -> dict:
    from .. import __version__
    from ..io._results import git_commit

    spec = plan.spec
    return {
        "name": spec.name,
        "description": spec.description,
        "sweep_file": plan.text,
        "sweep_source": plan.source,
        "set_overrides": list(plan.extra_set),
        "fingerprint": plan.fingerprint(),
        "base_scenario": plan.base_toml,
        "seed": spec.seed,
        "samples": spec.samples,
        "paired": spec.paired,
        "n_runs": plan.n_runs,
        "chunk_size": spec.chunk_size,
        "batch_width": spec.batch_width,
        "sampled_batch_width": plan.sampled_width,
        "grid_keys": list(plan.grid_keys),
        "grid_dims": list(plan.grid_dims),
        "cell_labels": [plan.cell_label(c) for c in range(len(plan.cells))],
        "metrics": list(metrics),
        "metrics_t_start": spec.metrics_t_start,
        "follower_ids": [int(f) for f in follower_ids],
        "phalanx_version": __version__,
        "git_commit": git_commit(),
        "dependencies": store.dependency_versions(),
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }


def layout_of(plan: SweepPlan, follower_ids, metrics) -> store.Layout:
    tr = plan.spec.traces
    return store.Layout(
        grid_dims=plan.grid_dims,
        grid_keys=plan.grid_keys,
        grid_coords=tuple(plan.grid_coordinate(i) for i in range(len(plan.grid_keys))),
        samples=plan.spec.samples,
        chunk_size=plan.spec.chunk_size,
        follower_ids=tuple(int(f) for f in follower_ids),
        metrics=tuple(metrics),
        inputs=plan.inputs,
        trace_vars=tuple(tr.vars) if tr else (),
        trace_time=trace_times(max(plan.cell_t_finals()), tr.rate) if tr else None,
    )


def _check_resume(out: Path, plan: SweepPlan, attrs_new: dict) -> dict:
    old = store.read_attrs(out)
    problems = []
    if old.get("fingerprint") != attrs_new["fingerprint"]:
        problems.append(
            "the sweep file or its resolved base scenario (with any --set) differs from the "
            "one the store was started with"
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
    t_final = max(plan.cell_t_finals()) if tr else 0.0
    out = []
    for c in chunks:
        runs = tuple(plan.chunk_runs(c))
        out.append(
            ChunkJob(
                chunk=c,
                runs=runs,
                overrides=tuple(tuple(plan.overrides(r)) for r in runs),
                base_toml=plan.base_toml,
                follower_ids=tuple(follower_ids),
                metrics=tuple(metrics),
                metrics_t_start=spec.metrics_t_start,
                trace_vars=tuple(tr.vars) if tr else (),
                trace_rate=tr.rate if tr else 0.0,
                trace_t_final=t_final,
                full_series=frozenset(spec.full_series),
                full_series_failed=spec.full_series_failed,
                batch_width=spec.batch_width,
                sampled_batch_width=plan.sampled_width,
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
    sweep file, its base scenario or phalanx changed). The store is locked for the whole call:
    a second process gets a StoreError naming the holder. `progress=True` shows a bar on
    stderr; a function is called with each chunk's result instead."""
    t0 = time.perf_counter()
    out = Path(out)
    follower_ids, metrics = outputs_of(plan)
    attrs = store_attrs(plan, follower_ids, metrics)
    _refuse_foreign(out)  # before the lock file goes in
    client = None
    if scheduler is not None:  # reach it before anything is written: a bad address leaves none
        check_scheduler_address(scheduler)
        client = _connect(scheduler)
    try:
        with store.locked(out):
            repaired = _open_store(out, plan, attrs, layout_of(plan, follower_ids, metrics), resume)
            report = _compute(plan, out, client, workers, progress, follower_ids, metrics)
    finally:
        if client is not None:
            client.close()
    report.repaired = repaired
    report.seconds = time.perf_counter() - t0
    return report


def _compute(plan, out, client, workers, progress, follower_ids, metrics) -> SweepReport:
    """Every chunk the store does not hold, written as it completes."""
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
            store.write_chunk(out, res.data, res.full)
            computed += res.data.sizes["run"]
            failed += int(np.sum(res.data.status.values != "ok"))
            on_chunk(res)

        if workers == 0 and client is None:
            set_process_defaults()
            for job in jobs:
                accept(run_chunk(job))
        elif jobs:
            _run_dask(jobs, accept, errors, client, workers)
    return SweepReport(plan.n_runs, done_runs, computed, failed, errors, 0.0)


def estimate_sweep(
    plan: SweepPlan,
    out: str | os.PathLike,
    *,
    resume: bool = False,
    scheduler: str | None = None,
    workers: int | None = None,
) -> SweepEstimate:
    """What `run_sweep` with these arguments would do, checked as it checks (the kept metrics
    and traces, the store it would create or resume) but without writing anything: the cells,
    runs and chunks, how many are left, and the time COST_MODEL gives."""
    out = Path(out)
    follower_ids, metrics = outputs_of(plan)
    if scheduler is not None:
        check_scheduler_address(scheduler)
    done: set[int] = set()
    state = "new"
    if store.is_store(out):
        store.read_attrs(out)  # a store of another format says so first
        if not resume:
            raise _store_exists(out)
        _check_resume(out, plan, store_attrs(plan, follower_ids, metrics))
        done, state = _verified_chunks(out), "resume"
    else:
        _refuse_foreign(out)
    t_finals = plan.cell_t_finals()
    per_run = [CORE_SECONDS_PER_FOLLOWER_SECOND * t * len(follower_ids) for t in t_finals]
    todo = [r for c in range(plan.n_chunks) if c not in done for r in plan.chunk_runs(c)]
    core = sum(per_run[plan.cell_of(r)] for r in todo)
    n_workers = None if scheduler is not None else (workers if workers is not None else _cores())
    n_workers = 1 if n_workers == 0 else n_workers  # 0: in this process
    return SweepEstimate(
        n_cells=len(plan.cells), samples=plan.spec.samples, n_runs=plan.n_runs,
        n_chunks=plan.n_chunks, done_runs=plan.n_runs - len(todo), to_compute=len(todo),
        workers=n_workers, core_seconds=core,
        wall_seconds=core / n_workers if n_workers else None, store_state=state,
    )  # fmt: skip


def _cores() -> int:
    return os.cpu_count() or 1


def _store_exists(out: Path) -> SweepRefused:
    return SweepRefused(
        f"{str(out)!r} already holds a sweep store; add --resume to continue it, or choose "
        "another --out"
    )


def _refuse_foreign(out: Path) -> None:
    if not store.is_store(out) and (out / manifest.NAME).is_file():
        raise store.lost_root(out)
    if not store.is_store(out) and store.foreign_entries(out):
        raise SweepRefused(f"{str(out)!r} exists and is not a sweep store; choose another --out")


def _open_store(
    out: Path, plan: SweepPlan, attrs: dict, layout: store.Layout, resume: bool
) -> list[str]:
    """Create the store, or check that an existing one is this sweep's and may be resumed, and
    mend what is damaged (returns what was found, one line each)."""
    if store.is_store(out):
        old = store.read_attrs(out)  # a store of another format says so first
        if not resume:
            raise _store_exists(out)
        _check_resume(out, plan, attrs)
        store.clean_partial(out)
        if _interrupted_creation(out):
            store.wipe(out)
            _create(out, plan, layout, attrs)
            return ["the store's creation had been interrupted: created it again"]
        return _mend(out, plan, layout, old)
    _refuse_foreign(out)
    _create(out, plan, layout, attrs)
    return []


def _create(out: Path, plan: SweepPlan, layout: store.Layout, attrs: dict) -> None:
    store.create(out, layout, attrs, *_fixed_by_plan(plan))


def _fixed_by_plan(plan: SweepPlan) -> tuple[np.ndarray, list]:
    draws = np.array([plan.draws(r) for r in range(plan.n_runs)], np.float64)
    overrides = [plan.overrides(r) for r in range(plan.n_runs)]
    return draws.reshape(plan.n_runs, -1), overrides


def _interrupted_creation(out: Path) -> bool:
    """A store without its manifest that never got a chunk: killed while it was created (the
    manifest is its last file). With chunks written, the manifest was lost: refused."""
    if (out / manifest.NAME).exists():
        return False
    if store.computed_anything(out):
        raise StoreError(
            f"{str(out)!r} is damaged: {manifest.NAME} is missing, so none of its computed "
            "runs can be verified; run the sweep again into a new --out"
        )
    return True


def _mend(out: Path, plan: SweepPlan, layout: store.Layout, attrs: dict) -> list[str]:
    """Verify every completed chunk: files made when the store was created are made again
    from the plan, damaged chunks are taken off the manifest (so they are computed again)."""
    found = store.damage(out)
    fixed = [d.part for d in found if d.chunk is None]
    if fixed:
        store.repair_fixed(out, layout, attrs, *_fixed_by_plan(plan), fixed)
    chunks: dict[int, manifest.Damage] = {}
    for d in found:
        if d.chunk is not None:
            chunks.setdefault(d.chunk, d)
    store.forget_chunks(out, set(chunks))
    lines = [f"restored {part} (remade from the sweep plan)" for part in fixed]
    return lines + [f"recomputing {d}" for d in chunks.values()]


def _verified_chunks(out: Path) -> set[int]:
    """The chunks a resume would keep (the dry run's view: nothing is mended)."""
    if _interrupted_creation(out):
        return set()
    return store.completed_chunks(out) - {d.chunk for d in store.damage(out)}


# A running scheduler answers within milliseconds; dask retries a refused connection until the
# timeout, so this is how long a mistyped port makes the user wait.
CONNECT_TIMEOUT = "10s"


def check_scheduler_address(address: str) -> None:
    """Refuse what cannot be a dask scheduler's address (before anything is written)."""
    from distributed.comm import parse_address, parse_host_port
    from distributed.comm.registry import backends

    try:
        scheme, loc = parse_address(address)
        if scheme not in backends:
            raise ValueError(f"unknown protocol {scheme!r} (known: {', '.join(sorted(backends))})")
        if scheme in ("tcp", "tls", "ws", "wss"):
            host, _port = parse_host_port(loc)
            if not host or any(c.isspace() or c in "/?#@" for c in host):
                raise ValueError(f"{host!r} is not a host name")
    except ValueError as exc:
        raise SweepRefused(
            f"--scheduler {address!r} is not a dask scheduler address ({exc}); expected e.g. "
            "tcp://host:8786"
        ) from None


def _connect(address: str):
    """A client of the scheduler at `address`; a SweepRefused if it cannot be reached. Not the
    process's default client (nor is the local cluster's): xarray would then take a distributed
    lock for every file this process writes, which fails for a write into memory."""
    from dask.distributed import Client

    try:
        return Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SweepRefused(f"cannot reach the dask scheduler {address!r}: {exc}") from None


def _run_dask(jobs, accept, errors, client, workers) -> None:
    """Submit every job, write each result as it comes. On Ctrl-C or SIGTERM the futures are
    cancelled and a local cluster is closed with its logs silenced, so the workers' cancelled
    tasks print nothing; the interrupt then goes on to the caller."""
    import logging

    from dask.distributed import Client, LocalCluster, as_completed

    logging.getLogger("distributed").setLevel(logging.ERROR)
    cluster = None
    own = client is None
    if own:
        # Workers are spawned with this environment: one XLA thread each.
        os.environ["XLA_FLAGS"] = XLA_SINGLE_THREAD
        n = workers or _cores()
        with _workers_ignore_ctrl_c():
            cluster = LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                silence_logs=logging.CRITICAL,  # a retried task is no error; ours are reported
            )  # fmt: skip
        client = Client(cluster, set_as_default=False)
    futures: dict = {}
    stopped = False
    try:
        # run_chunk is looked up here, at call time: the seam the retry test replaces
        futures = {
            client.submit(
                run_chunk, job, key=f"phalanx-chunk-{job.chunk}-{id(job)}", pure=False,
                retries=TASK_RETRIES,
            ): job
            for job in jobs
        }  # fmt: skip
        for fut in as_completed(futures, loop=client.loop):
            job = futures[fut]
            try:
                res = fut.result()
            except Exception as exc:  # failed on every try: its chunk stays missing (resume)
                errors.append(
                    f"chunk {job.chunk} (runs {job.runs[0]}..{job.runs[-1]}): "
                    f"{type(exc).__name__}: {exc} (after {TASK_RETRIES} retries)"
                )
                continue
            accept(res)
            fut.release()
    except BaseException:  # Ctrl-C, SIGTERM: nothing more is submitted or awaited
        stopped = True
        _quiet()
        with contextlib.suppress(Exception):
            client.cancel(list(futures), force=True)
        raise
    finally:
        if cluster is not None and not stopped:
            client.close()
            cluster.close()
        elif cluster is not None:  # quietly, not waiting long for workers in a cancelled task
            with contextlib.suppress(Exception):
                client.close(timeout=5)
            with contextlib.suppress(Exception):
                cluster.close(timeout=5)


@contextlib.contextmanager
def _workers_ignore_ctrl_c() -> Iterator[None]:
    """Start the worker processes with SIGINT ignored (a disposition a new process inherits):
    Ctrl-C in a terminal reaches the whole process group, and a worker would answer it with
    tracebacks of its cancelled tasks. This process stops them itself. (A Ctrl-C during the
    few seconds of cluster start-up is lost; the next one counts.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous if previous is not None else signal.SIG_DFL)


def _quiet() -> None:
    """Silence distributed's loggers in this process (the client, the nanny monitors) for the
    shutdown: a task cancelled on purpose is no error to report."""
    import logging

    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)
