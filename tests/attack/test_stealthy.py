"""The worst attack an on-board detector does not see (`--stealthy`, attack/_stealth.py): its
replay, simulated as `phalanx run` simulates attack.toml, raises no alarm; an attack that
alarms is scaled down until it raises none; the command line writes it and says so."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from tests.cli.helpers import assert_bad_input, invoke

import phalanx as px
from phalanx.attack._objective import make_objective, trace_of_dataset
from phalanx.attack._stealth import alarms_of, scaled_tables, undetected
from phalanx.attack._synthesize import setup_problem

pytestmark = pytest.mark.slow  # reverse-mode compilation of the event scan with a detector

T = 3.0
THRESHOLD = 25.0
BASE = {
    "sim.t_final": T, "sim.control_rate": 100.0, "sensors.preset": "small-robot",
    "controller.rbf.levels": [-1.0, 1.0],
}  # fmt: skip


def onboard() -> px.Scenario:
    return px.load_scenario("paper-sine", set=BASE).replace(
        {"detector": {"kind": "cusum", "threshold": THRESHOLD}}
    )


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """`phalanx attack --stealthy cusum --threshold 25` of onboard(): its output folder (one
    synthesis, shared: its compilation is this module's cost)."""
    from typer.testing import CliRunner

    out = tmp_path_factory.mktemp("stealthy") / "out"
    sets = [a for k, v in BASE.items() if k != "controller.rbf.levels"
            for a in ("--set", f"{k}={v}")]  # fmt: skip
    result = invoke(CliRunner(), "attack", "paper-sine", *sets, "--set",
                    "controller.rbf.levels=[-1.0, 1.0]", "--stealthy", "cusum", "--threshold",
                    str(THRESHOLD), "--budget", "v=0.3,omega=0.3", "--iterations", "4",
                    "--restarts", "1", "--lr", "0.05", "--objective-window", f"1:{T}",
                    "--sine-frequencies", "2", "--sine-phases", "1", "--out", str(out),
                    "--quiet")  # fmt: skip
    assert result.exit_code == 0, result.output
    return out


def test_the_stealthy_attacks_replay_raises_no_alarm(written):
    report = (written / "report.md").read_text()
    assert "stealthy: the cusum detector's statistic kept below its threshold 25" in report
    assert "Its replay raises no alarm (checked by simulation)" in report
    # checked again here by simulation of the written scenario, not by the synthesis' word
    scn = px.load_scenario(written / "attack.toml")
    assert scn.detector is not None and scn.detector.threshold == THRESHOLD
    again = px.simulate(scn)
    assert alarms_of(again) == 0 and np.nanmax(again.detector_statistic.values) <= THRESHOLD
    assert again.sizes["time"] == scn.sim.control_rate * T + 1  # every sample recorded
    # and it is an attack: false data on the links, doing more than no attack does
    assert np.abs(again.attack_v.values[np.isfinite(again.attack_v.values)]).max() > 0.0
    clean = px.simulate(onboard().replace({"attacks": []}))
    assert alarms_of(clean) == 0
    objective = make_objective("rms_e1", 1.0, T)
    no_attack = float(objective(trace_of_dataset(clean)))
    assert float(objective(trace_of_dataset(again))) > no_attack
    # the optimiser climbed from no attack (its first iterate, the objective itself)
    history = xr.load_dataset(written / "attack.nc", engine="h5netcdf")
    assert float(history.objective.values[0, 0]) == pytest.approx(no_attack, rel=1e-9)


def test_the_api_takes_the_detector_to_evade():
    problem = setup_problem(onboard().replace({"detector": None}), budget="v=0.3",
                            stealthy={"kind": "cusum", "threshold": THRESHOLD})  # fmt: skip
    assert problem.stealth is not None and problem.stealth.threshold == THRESHOLD
    assert problem.base.detector is not None and problem.base.sim.sample_rate == 100.0
    import inspect

    assert "stealthy" in inspect.signature(px.synthesize_attack).parameters


def test_the_same_budget_unhidden_is_seen():
    bias = onboard().replace({"attacks": [
        {"transmitter": 0, "field": "v", "signal": {"kind": "constant", "value": 0.3}},
    ]})  # fmt: skip
    assert alarms_of(px.simulate(bias)) > 0


def test_an_attack_that_alarms_is_scaled_down_until_it_raises_none():
    problem = setup_problem(onboard(), stealthy="cusum", budget="v=0.3,omega=0.3",
                            objective_window=(1.0, T))  # fmt: skip
    z = np.full(problem.shape, 3.0)  # ~ the full bound on every channel: seen at once
    tables = [problem.basis.table(s) for s in problem.signals(z)]
    loud = px.simulate(problem.scenario_of_tables(tables))
    assert alarms_of(loud) > 0
    scn, _, ds, failure, check = undetected(problem, z, "test")
    assert failure is None and check.alarms == 0 and 0.0 < check.scale < 1.0
    assert check.alarms_unscaled == alarms_of(loud)
    assert alarms_of(ds) == 0 and alarms_of(px.simulate(scn)) == 0
    # the bisection's bracket: 2^-10 more of the attack alarmed
    assert 0.0 < check.alarming_scale - check.scale <= 2.0**-10
    louder = scaled_tables(tables, check.alarming_scale)
    assert alarms_of(px.simulate(problem.scenario_of_tables(louder))) > 0


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (["--stealthy", "cusum"], ["no [detector] of kind 'cusum'", "--calibration"]),
        (["--calibration", "c.toml"], ["--calibration and --threshold go with --stealthy"]),
        (["--stealthy", "cusum", "--threshold", "5", "--calibration", "c.toml"], ["not both"]),
        (["--stealthy", "cusm", "--threshold", "5"], ["detector", "did you mean 'cusum'"]),
        (["--stealthy", "cusum", "--calibration", "missing.toml"], ["missing.toml", "no such"]),
    ],
    ids=["no-detector", "calibration-alone", "both", "kind", "no-file"],
)
def test_bad_stealthy_options_give_one_line_and_exit_2(tmp_path, args, fragments):
    from typer.testing import CliRunner

    result = invoke(CliRunner(), "attack", "paper-sine", "--set", "sim.control_rate=100",
                    "--set", f"sim.t_final={T}", *args, "--out", str(tmp_path / "o"))  # fmt: skip
    assert_bad_input(result, *fragments)


def test_the_sinusoid_warm_start_runs_in_float64_in_a_float32_process():
    # the API's warm_start="sinusoid" simulates the grid before the synthesis: scoped float64
    import jax

    from phalanx.attack._synthesize import _warm_start

    with jax.enable_x64(False):  # a process that never asked for float64
        scn = px.load_scenario("paper-sine", ["sim.t_final=0.3", "sim.control_rate=50",
                                              "controller.rbf.levels=[-1.0, 1.0]"])  # fmt: skip
        z = _warm_start(setup_problem(scn, budget="v=0.3"), "sinusoid")
    assert z.shape[0] == 3 and z.dtype.name == "float64"
