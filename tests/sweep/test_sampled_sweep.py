"""A sweep over the sampled-data loop's keys: every run goes through the sampled engine, keeps
its metrics, and replays alone bit for bit."""

from __future__ import annotations

import numpy as np

from phalanx.sweep import _store as store
from phalanx.sweep._replay import replay
from phalanx.sweep._runner import run_sweep
from phalanx.sweep._spec import load_sweep

SWEEP = """
name = "tiny-network"
base = "paper-sine"
set = ["sim.t_final=1.0", "sim.control_rate=100"]
metrics_t_start = 0.5

[grid]   # one compiled program: the packet buffers of 10 and 50 ms have one size
"network.delay" = [0.01, 0.05]
"network.loss" = [0.0, 0.3]
"""


def test_a_sweep_over_delay_and_loss_runs_and_replays(tmp_path):
    path = tmp_path / "net.toml"
    path.write_text(SWEEP)
    report = run_sweep(load_sweep(str(path)), tmp_path / "store", workers=0)
    assert report.computed == 4 and not report.task_errors
    runs = store.open_runs(tmp_path / "store")
    assert list(runs.status.values) == ["ok"] * 4
    rms = runs["rms_e1"].values
    assert np.all(np.isfinite(rms))
    assert len({tuple(np.round(r, 12)) for r in rms}) == 4  # the keys change the runs
    again = replay(tmp_path / "store", 3)
    assert again.identical, again.mismatches
