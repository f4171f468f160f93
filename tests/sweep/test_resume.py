"""A sweep killed with SIGKILL at a random moment after its first chunk, then resumed, holds every
run exactly once and nothing corrupt."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from phalanx.sweep import _store as store
from phalanx.sweep._runner import run_sweep
from phalanx.sweep._spec import load_sweep

SWEEP = """
name = "killme"
base = "paper-sine"
set = ["sim.t_final=1.0"]
samples = 10
seed = 3
chunk_size = 1
metrics_t_start = 0.5

[random]
"robots[*].params.d1" = { dist = "relative", p = 0.2 }
"attacks[*].signal.phase" = { dist = "uniform", low = 0.0, high = "2*pi" }

[traces]
vars = ["e1"]
rate = 2.0
"""


@pytest.mark.slow
def test_killed_sweep_resumes_with_every_run_once(tmp_path):
    sweep_file = tmp_path / "kill.toml"
    sweep_file.write_text(SWEEP)
    out = tmp_path / "store"
    proc = subprocess.Popen(
        [sys.executable, "-m", "phalanx.sweep", "sweep", str(sweep_file), "--out", str(out),
         "--workers", "0", "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 150
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "status" / "zarr.json").is_file() and store.completed_chunks(out, 10):
                break
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read().decode()
        time.sleep(random.uniform(0.0, 1.0))  # somewhere in later chunks (or mid-write)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # the process group of the process we started
        proc.wait()
    plan = load_sweep(sweep_file)
    before = store.completed_chunks(out, plan.chunks_per_cell)
    assert 1 <= len(before) <= 10
    report = run_sweep(plan, out, resume=True, workers=0)
    assert report.done_before == len(before) and report.computed == 10 - len(before)
    assert not list(out.rglob("*.partial"))  # what a killed write left is cleaned
    ds = store.open_runs(out)
    assert list(ds.run.values) == list(range(10))  # every run exactly once
    assert (ds.status.values == "ok").all()
    assert np.isfinite(ds.rms_e1.values).all() and np.isfinite(ds.trace_e1.values).all()
    # runs computed before and after the kill agree with a fresh computation of the same run
    from phalanx.sweep._replay import replay

    for run in (min(before), 9):
        assert replay(out, run).identical
