"""A sweep over the sampled-data loop's keys: every run goes through the sampled engine, keeps
its metrics, and replays alone bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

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


DRAWS = """
name = "tiny-sampled-mc"
base = "paper-sine"
set = ["sim.t_final=0.5", "sim.control_rate=100"]
samples = 3
chunk_size = 3          # one batch of 3 lanes
seed = {seed}
{width}
full_series = [0, 1, 2]

[random]                # a low speed limit fails some runs part way: a lane of the batch
"robots[*].params.m_b" = {{ dist = "relative", p = 0.2 }}
"sim.max_speed" = {{ dist = "uniform", low = 6.0, high = 9.0 }}
"""


def _sweep(tmp_path, name: str, width: str = "", seed: int = 3):
    path = tmp_path / f"{name}.toml"
    path.write_text(DRAWS.format(seed=seed, width=width))
    out = tmp_path / name
    report = run_sweep(load_sweep(str(path)), out, workers=0)
    assert report.computed == 3 and not report.task_errors
    return out


def _simulated(store_path, run: int):
    """`phalanx.simulate` of a stored run's scenario (its partial result if it fails)."""
    import phalanx as px
    from phalanx._errors import SimulationError
    from phalanx.sweep._spec import scenario_from

    attrs = store.read_attrs(store_path)
    overrides = [str(o) for o in store.open_runs(store_path).sel(run=run).overrides.values]
    try:
        return px.simulate(scenario_from(attrs["base_scenario"], overrides, f"run {run}"))
    except SimulationError as exc:
        return exc.dataset


def _full(store_path, run: int):
    import xarray as xr

    return xr.open_dataset(store_path / "full" / f"run-{run:06d}.nc")


@pytest.mark.slow
def test_sampled_draws_run_as_one_batch_and_replay_bit_for_bit(tmp_path):
    out = _sweep(tmp_path, "batched", width="sampled_batch_width = 3")
    assert store.read_attrs(out)["sampled_batch_width"] == 3
    runs = store.open_runs(out)
    assert sorted(set(runs.status.values)) == ["failed", "ok"]  # a lane failed, others did not
    for run in range(3):
        mine, alone = _full(out, run), _simulated(out, run)
        assert np.array_equal(mine.time.values, alone.time.values)  # failed: up to the failure
        # vmapped lanes agree with `simulate` to rounding, not bit for bit
        # (sim/_sampled_batch.py); the replay runs the stored width and is bit-identical
        for var in alone.data_vars:
            if np.issubdtype(alone[var].dtype, np.floating):
                np.testing.assert_allclose(mine[var].values, alone[var].values, rtol=1e-9,
                                           atol=1e-9, err_msg=var)  # fmt: skip
        again = replay(out, run)
        assert again.identical, again.mismatches
        for var in again.dataset.data_vars:
            assert np.array_equal(again.dataset[var].values, mine[var].values, equal_nan=True)


@pytest.mark.slow
def test_sampled_width_one_is_simulate_bit_for_bit(tmp_path):
    out = _sweep(tmp_path, "alone")  # the default: each run alone
    assert store.read_attrs(out)["sampled_batch_width"] == 1
    for run in range(3):
        mine, alone = _full(out, run), _simulated(out, run)
        for var in alone.data_vars:
            assert np.array_equal(mine[var].values, alone[var].values, equal_nan=True), var


def test_host_stepped_runs_are_not_batched():
    """A MuJoCo body steps one state at a time: such runs run alone, sampled runs of one
    structure share a batch, a continuous run is batched by its own key."""
    pytest.importorskip("mujoco")
    from phalanx.scenario._build import build
    from phalanx.scenario._load import load_scenario
    from phalanx.sweep._execute import _batches

    def built(*changes):
        return build(load_scenario("paper-sine", ["sim.t_final=0.5", *changes]))

    mujoco = ('plant={kind="mujoco", friction=2.0}', "sim.control_rate=100")
    builts = {
        0: built(*mujoco),
        1: built("sim.control_rate=100"),
        2: built(*mujoco),
        3: built("sim.control_rate=100", "robots[2].params.m_b=27.0"),
        4: built(),
    }
    assert sorted(_batches(builts, 1, 4)) == [[0], [1, 3], [2], [4]]
