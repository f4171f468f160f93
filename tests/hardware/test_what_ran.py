"""A hardware run says what it modelled (issue 26): under motor limits what reached the wheels
(`tau_applied` beside the command, torque metrics and Fig. 5 from it, the limit recorded and
drawn), and every effect in force with its numbers (the run command's `hardware:` line and the
result's attrs)."""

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


def test_the_comparison_s_torques_are_those_at_the_wheels(limited):
    from phalanx.io._compare_figures import compare_torques

    ideal = px.simulate(px.load_scenario("paper-sine", SHORT))
    fig = compare_torques({"limited": limited, "ideal": ideal})
    assert fig.get_suptitle() == "torques at the wheels"
    ax = fig.axes[0]  # follower 1, the right wheel
    lines = [ln for ln in ax.lines if len(ln.get_ydata()) > 2]
    np.testing.assert_array_equal(
        lines[0].get_ydata(), limited.tau_applied.sel(robot=1, wheel="right")
    )
    np.testing.assert_array_equal(lines[1].get_ydata(), ideal.tau.sel(robot=1, wheel="right"))
    limits = sorted(ln.get_ydata()[0] for ln in ax.lines if len(ln.get_ydata()) == 2)
    assert limits == [-LIMIT, LIMIT]  # the limited run's limit, none for the ideal one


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


def test_a_result_and_the_run_command_say_what_the_run_modelled(limited, tmp_path):
    from typer.testing import CliRunner

    from phalanx.cli._commands import app

    said = limited.attrs["hardware"]
    assert said == ("motors: torque limit 120 N m (robots 1, 2, 3), "
                    "torque limit 120 N m, lag 10 ms (robot 4)")  # fmt: skip
    args = ["run", "paper-sine", *(a for s in SHORT for a in ("--set", s)), "--set",
            f"actuators.torque_limit={LIMIT}", "--set", "robots[4].actuators={motor_lag=0.01}",
            "--no-figures", "--out", str(tmp_path / "run")]  # fmt: skip
    out = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    assert out.exit_code == 0, out.output
    assert f"hardware: {said}" in out.stdout


def test_every_effect_in_force_is_named_with_its_numbers():
    from phalanx.scenario._effects import effects_in_force

    scn = px.load_scenario("paper-sine", [
        "sim.control_rate=100", 'sim.control_offsets="staggered"', 'sensors.preset="small-robot"',
        "robots[2].sensors={noise={l=0.05}}", "network.delay=0.02", "network.jitter=0.005",
        "network.loss={model='gilbert-elliott', rate=0.1, burst=4}",
        "network.links=[{transmitter=0, receiver=2, delay=0.1, message_rate=50}]",
        'attacks=[{kind="dos", transmitter=0, start=1.0, end=2.0}, '
        '{kind="replay", transmitter=1, receiver=3, start=3.0, end=4.0, lag=0.5}]',
    ])  # fmt: skip
    said = effects_in_force(scn, [1, 2, 3, 4])
    assert said[0].startswith("sensors: noise l 0.01 m, phi 0.002 rad, theta 0.005 rad;")
    assert "encoders 4096 counts/rev (robots 1, 3, 4), noise l 0.05 m" in said[0]
    assert said[1] == ("network: delay 20 ms, jitter 5 ms, loss 10 % (gilbert-elliott, bursts "
                       "of 4); 0 -> 2: delay 100 ms, packets at 50 Hz")  # fmt: skip
    assert said[2] == ("packet attacks: denial of service on 0 -> every follower in [1, 2) s, "
                       "replay 0.5 s old on 1 -> 3 in [3, 4) s")  # fmt: skip
    assert said[3] == "controllers staggered over the period"
    assert effects_in_force(px.load_scenario("paper-sine"), [1, 2, 3, 4]) == []
    noise_only = px.load_scenario(
        "paper-sine", ["sim.control_rate=100", "sensors={noise={l=0.02}}"]
    )
    assert effects_in_force(noise_only, [1, 2, 3, 4]) == ["sensors: noise l 0.02 m"]
    continuous = px.load_scenario("paper-sine", ["actuators.torque_limit=90"])  # no control_rate
    assert effects_in_force(continuous, [1, 2, 3, 4]) == ["motors: torque limit 90 N m"]
