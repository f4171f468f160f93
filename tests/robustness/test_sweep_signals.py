"""Sweeps stopped by signals, and scheduler addresses that cannot work, through the real console
script: a sweep killed (SIGKILL) or interrupted (SIGINT) at seeded moments resumes with every run
exactly once, bit-identical to an uninterrupted sweep; Ctrl-C (SIGINT to the process group, as a
terminal sends it) and SIGTERM of a dask sweep stop with one line, exit 130 / 143, no worker
traceback, an intact store; a bad --scheduler is refused before anything is written."""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

import phalanx as px
from phalanx.sweep import _store as store

from .harness import PHALANX, Case, assert_clean, run_case, run_cli

pytestmark = pytest.mark.timeout(600)

SWEEP = """
name = "signals"
base = "paper-sine"
set = ["sim.t_final=1.0"]
samples = 10
seed = 7
chunk_size = 1
metrics_t_start = 0.5
full_series = [3]

[random]
"robots[*].params.d1" = { dist = "relative", p = 0.2 }
"attacks[*].signal.phase" = { dist = "uniform", low = 0.0, high = "2*pi" }

[traces]
vars = ["e1"]
rate = 2.0
"""
N_RUNS = 10
SEED = 20261217  # the moments of the kills


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The uninterrupted sweep."""
    folder = tmp_path_factory.mktemp("reference")
    (folder / "sweep.toml").write_text(SWEEP)
    proc = run_cli("sweep", "sweep.toml", "--out", "store", "--workers", "0", "-q", cwd=folder)
    assert proc.returncode == 0, proc.stderr
    return folder / "store"


def _start(cwd: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [PHALANX, "sweep", "sweep.toml", "--out", "store", "-q", *extra],
        cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True, env={**os.environ, "COLUMNS": "200", "NO_COLOR": "1"},
    )  # fmt: skip


def _after_next_chunk(proc: subprocess.Popen[str], out: Path, delay: float) -> int:
    """Wait until the manifest lists a chunk more than now (so the process computes), and
    `delay` more seconds; the chunks listed."""
    before = len(store.completed_chunks(out))
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if len(store.completed_chunks(out)) > before:
            break
        time.sleep(0.02)
    time.sleep(delay)
    return len(store.completed_chunks(out))


def _stop(proc: subprocess.Popen[str], sig: int, group: bool) -> tuple[str, str]:
    if proc.poll() is None:
        if group:
            os.killpg(proc.pid, sig)  # the group of the process we started, as a terminal
        else:
            os.kill(proc.pid, sig)
    try:
        return proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()


def _assert_same(reference: Path, out: Path) -> None:
    """Every run exactly once, every stored value and kept series bit-identical."""
    assert store.damage(out) == []
    mine, ref = px.open_sweep(out), px.open_sweep(reference)
    assert list(mine.run.values) == list(range(N_RUNS))
    for name, var in ref.data_vars.items():
        a, b = var.values, mine[name].values
        if a.dtype.kind == "f":
            a, b = store.bits(a), store.bits(b)
        np.testing.assert_array_equal(a, b, err_msg=str(name))
    assert (out / "full" / "run-000003.nc").is_file()


def _kill_then_interrupt(cwd: Path, out: Path, rng: random.Random, scale: float) -> list[int]:
    """A hard kill after a chunk, then a Ctrl-C after another, at seeded moments scaled by
    `scale`; the chunks complete after each. Empty if the sweep ended before the Ctrl-C."""
    seen = []
    for sig in (signal.SIGKILL, signal.SIGINT):
        proc = _start(cwd, "--workers", "0", *(["--resume"] if out.exists() else []))
        _after_next_chunk(proc, out, scale * rng.uniform(0.0, 1.5))
        stdout, stderr = _stop(proc, sig, group=True)
        done = len(store.completed_chunks(out))
        seen.append(done)
        assert store.damage(out) == []  # what is listed is intact, whenever it stopped
        if sig == signal.SIGINT:
            if proc.returncode == 0:  # it had finished: the Ctrl-C came too late
                return []
            assert_clean(subprocess.CompletedProcess([], proc.returncode, stdout, stderr), 130,
                         f"{done}/{N_RUNS} runs are complete in 'store'")  # fmt: skip
            assert "--resume` continues" in stderr
    return seen


def test_killed_and_interrupted_at_seeded_moments_resumes_bit_identical(reference, tmp_path):
    """Killed, interrupted, then resumed to the end: the same sweep, bit for bit. A Ctrl-C that
    comes after the sweep's end is tried again, sooner, on a fresh store; never passed over."""
    (tmp_path / "sweep.toml").write_text(SWEEP)
    out = tmp_path / "store"
    rng = random.Random(SEED)
    for scale in (1.0, 0.3, 0.0):
        if out.exists():
            shutil.rmtree(out)
        seen = _kill_then_interrupt(tmp_path, out, rng, scale)
        if seen:
            break
    else:
        pytest.fail("the sweep ended before the Ctrl-C at every timing tried")
    proc = run_cli("sweep", "sweep.toml", "--out", "store", "--resume", "--workers", "0", "-q",
                   cwd=tmp_path)  # fmt: skip
    assert_clean(proc, 0, "")
    assert f"{N_RUNS}/{N_RUNS} runs" in proc.stdout
    assert not list(out.rglob("*.partial"))
    _assert_same(reference, out)
    assert seen[0] >= 1


@pytest.mark.parametrize(("sig", "group", "code"), [(signal.SIGINT, True, 130),
                                                     (signal.SIGTERM, False, 143)])  # fmt: skip
def test_a_dask_sweep_stops_quietly_on_a_signal(tmp_path, sig, group, code):
    """A signal after the first chunk stops the dask sweep with one line; one that comes after
    the sweep's end is tried again, sooner, on a fresh store; never passed over."""
    (tmp_path / "sweep.toml").write_text(SWEEP)
    out = tmp_path / "store"
    for delay in (0.3, 0.0):
        if out.exists():
            shutil.rmtree(out)
        proc = _start(tmp_path, "--workers", "1")  # one worker compiles once, not twice
        _after_next_chunk(proc, out, delay)
        stdout, stderr = _stop(proc, sig, group)
        if proc.returncode != 0:
            break
    else:
        pytest.fail("the sweep ended before the signal at every timing tried")
    done = len(store.completed_chunks(out))
    assert_clean(subprocess.CompletedProcess([], proc.returncode, stdout, stderr), code,
                 f"{done}/{N_RUNS} runs are complete in 'store'; `phalanx sweep sweep.toml "
                 "--out store --resume` continues")  # fmt: skip
    assert "CancelledError" not in stderr and len(stderr.strip().splitlines()) == 1, stderr
    assert store.damage(out) == []


@pytest.mark.parametrize(
    ("address", "message"),
    [
        ("not an address", "--scheduler 'not an address' is not a dask scheduler address"),
        ("tcp://:8786", "'' is not a host name"),
        ("foo://host:1", "unknown protocol 'foo'"),
        ("tcp://127.0.0.1:9", "cannot reach the dask scheduler 'tcp://127.0.0.1:9'"),
    ],
)
def test_a_bad_scheduler_is_refused_before_anything_is_written(tmp_path, address, message):
    (tmp_path / "sweep.toml").write_text(SWEEP)
    dry = ("--dry-run",) if address == "not an address" else ()  # checked there too
    args = ("sweep", "sweep.toml", "--out", "store", "--scheduler", address, *dry)
    run_case(Case(address, args, 2, message, must_not_exist=("store",)), tmp_path)
