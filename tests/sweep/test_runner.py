"""The runner: one writer per store (the lock), and dask's retries of a task that crashed
before its chunk is reported missing."""

from __future__ import annotations

import functools
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from phalanx._errors import StoreError
from phalanx.sweep import _runner
from phalanx.sweep import _store as store
from phalanx.sweep._execute import run_chunk
from phalanx.sweep._spec import load_sweep

from ._synthetic import make_store

TINY = """
name = "retry"
base = "paper-sine"
set = ["sim.t_final=0.5"]
samples = 2
chunk_size = 1
metrics_t_start = 0.0
[random]
"robots[*].params.m_b" = { dist = "relative", p = 0.2 }
"""


def crash_first_attempt(markers: Path, job):
    """A chunk's task that crashes the first time it runs for each chunk (on any worker)."""
    marker = markers / f"chunk-{job.chunk}"
    if not marker.exists():
        marker.write_text("crashed")
        raise RuntimeError(f"injected crash of chunk {job.chunk}")
    return run_chunk(job)


def always_crash(markers: Path, job):
    (markers / f"chunk-{job.chunk}-{uuid.uuid4().hex}").write_text("crashed")
    raise RuntimeError("injected crash")


def test_a_store_in_use_is_refused_with_its_holder(tmp_path):
    out, plan = make_store(tmp_path, samples=2, chunks=[0])
    with store.locked(out):
        with pytest.raises(StoreError, match=r"is in use by another sweep \(pid \d+ on .* since "):
            _runner.run_sweep(plan, out, resume=True, workers=0)
        with pytest.raises(StoreError, match="is in use"):
            with store.locked(out):
                pass
    assert store.completed_chunks(out, plan.chunks_per_cell) == {0}  # nothing written
    with store.locked(out):  # released: free again
        pass


def test_a_lock_held_by_another_process_names_that_process(tmp_path):
    out = tmp_path / "store"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(out)], stdout=subprocess.PIPE, stdin=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(StoreError) as exc:
            with store.locked(out):
                pass
        assert f"{str(out)!r} is in use by another sweep (pid {holder.pid} on " in str(exc.value)
        assert "-c" in str(exc.value)  # and its command line
    finally:
        holder.communicate("release\n", timeout=60)  # the holder ends; so does its lock
    with store.locked(out):
        pass


HOLD = """
import sys
from pathlib import Path
from phalanx.sweep import _store
with _store.locked(Path(sys.argv[1])):
    print("held", flush=True)
    sys.stdin.readline()
"""


@pytest.mark.slow
def test_a_crashed_task_is_retried_before_it_counts_as_failed(tmp_path, monkeypatch):
    """The seam: the runner submits `_runner.run_chunk`, looked up when it submits; workers
    import this module to run the replacement (a partial, pickled by reference)."""
    injected = tmp_path / "markers"
    injected.mkdir()
    sweep = tmp_path / "retry.toml"
    sweep.write_text(TINY)
    plan = load_sweep(sweep)
    monkeypatch.setattr(_runner, "run_chunk", functools.partial(crash_first_attempt, injected))
    report = _runner.run_sweep(plan, tmp_path / "store", workers=1)
    assert report.task_errors == [] and report.computed == 2
    assert sorted(p.name for p in injected.iterdir()) == ["chunk-0", "chunk-1"]  # each crashed
    runs = store.open_runs(tmp_path / "store")
    assert list(runs.status.values) == ["ok", "ok"] and np.isfinite(runs.rms_e1.values).all()
    # a task that crashes every time: tried 1 + TASK_RETRIES times, then reported missing
    monkeypatch.setattr(_runner, "run_chunk", functools.partial(always_crash, injected))
    report = _runner.run_sweep(plan, tmp_path / "store2", workers=1)
    assert report.computed == 0 and len(report.task_errors) == 2
    assert "RuntimeError: injected crash (after 2 retries)" in report.task_errors[0]
    attempts = [p.name for p in injected.iterdir() if p.name.count("-") == 2]
    assert len(attempts) == 2 * (1 + _runner.TASK_RETRIES)
    assert store.completed_chunks(tmp_path / "store2", plan.chunks_per_cell) == set()
