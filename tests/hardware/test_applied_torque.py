"""Under motor limits a result says what reached the wheels: `tau_applied` beside the command,
torque metrics and Fig. 5 from it, the limit recorded and drawn (issue 26)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

import phalanx as px

pytestmark = pytest.mark.filterwarnings("ignore:.*never settles")  # a 6 s run does not

LIMIT = 120.0
SHORT = ["sim.t_final=6", "sim.control_rate=100"]


@pytest.fixture(scope="module")
def limited():
    """paper-sine's first 6 s at 100 Hz with a 120 N m limit, follower 4 with a 10 ms lag."""
    scn = px.load_scenario(
        "paper-sine",
        [*SHORT, f"actuators.torque_limit={LIMIT}", "robots[4].actuators={motor_lag=0.01}"],
    )
    return px.simulate(scn)


def test_the_torque_at_the_wheels_is_recorded_beside_the_command(limited):
    ds = limited
    cmd, applied = ds.tau.sel(robot=[1, 2, 3]), ds.tau_applied.sel(robot=[1, 2, 3])
    assert float(np.abs(cmd).max()) > LIMIT  # the command exceeds the limit here ...
    np.testing.assert_array_equal(applied, np.clip(cmd, -LIMIT, LIMIT))  # ... the wheels not
    lagged, lag_cmd = ds.tau_applied.sel(robot=4), ds.tau.sel(robot=4)
    assert float(np.abs(lagged).max()) <= LIMIT
    assert float(lagged.isel(time=0).max()) == 0.0  # the motor starts at rest
    assert not np.allclose(lagged, np.clip(lag_cmd, -LIMIT, LIMIT))
    np.testing.assert_array_equal(ds.torque_limit.sel(robot=[1, 2, 3, 4]), LIMIT)
    assert np.isnan(float(ds.torque_limit.sel(robot=0)))


def test_torque_metrics_read_what_reached_the_wheels(limited, tmp_path):
    table = px.metrics(limited)
    assert table.attrs["torque"] == "tau_applied"
    assert table["peak_tau"].max() <= LIMIT
    again = px.open_result(px.save(limited, tmp_path / "result.nc"))
    assert "tau_applied" in again and px.metrics(again)["peak_tau"].max() <= LIMIT


def test_fig5_draws_the_limit_and_says_at_the_wheels(limited):
    fig = px.plots.torques(limited)
    ax = fig.axes[0]
    limits = sorted({ln.get_ydata()[0] for ln in ax.lines if ln.get_linestyle() == "--"})
    assert limits == [-LIMIT, LIMIT]
    assert "at the wheels" in ax.get_title()
    solid = [np.abs(ln.get_ydata()).max() for ln in ax.lines if ln.get_linestyle() == "-"]
    dotted = [np.abs(ln.get_ydata()).max() for ln in ax.lines if ln.get_linestyle() == ":"]
    assert len(solid) == len(dotted) == 4 and max(solid) <= LIMIT < max(dotted)


def test_without_actuators_nothing_is_added():
    ds = px.simulate(px.load_scenario("paper-sine", SHORT))
    assert "tau_applied" not in ds and "torque_limit" not in ds
    assert px.metrics(ds).attrs["torque"] == "tau"


def test_the_run_table_says_the_torque_is_at_the_wheels(limited, tmp_path):
    from typer.testing import CliRunner

    from phalanx.cli._commands import app

    path = px.save(limited, tmp_path / "result.nc")
    out = CliRunner().invoke(app, ["metrics", str(path)], env={"COLUMNS": "120"})
    assert out.exit_code == 0, out.output
    assert "at wheels" in out.stdout
