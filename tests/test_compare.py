"""`phalanx compare`: one scenario per controller, the table, the files, and the paper's
claim that attack compensation matters: without it (dsc-rbfn) the sine attack of paper-sine
gives far larger formation errors than with it (secure). 30 s horizon, 20 Hz output."""

from __future__ import annotations

import pandas as pd
import pytest
from typer.testing import CliRunner

from phalanx.cli._commands import app
from phalanx.io._results import load
from phalanx.scenario._load import load_scenario
from phalanx.sweep._compare import controller_plan
from phalanx.sweep._spec import run_scenario

HORIZON = ["--set", "sim.t_final=30", "--set", "sim.sample_rate=20"]


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare")
    r = CliRunner().invoke(
        app,
        [
            "compare",
            "paper-sine",
            "--controllers",
            "secure,dsc-rbfn",
            "--out",
            str(out),
            *HORIZON,
            "--quiet",
        ],
        env={"COLUMNS": "200"},
    )
    return out, r


@pytest.mark.slow
def test_compare_writes_table_and_files(compared):
    out, r = compared
    assert r.exit_code == 0, (r.output, r.exception)
    assert "formation metrics" in r.output and "dsc-rbfn" in r.output
    for name in ("report.md", "metrics.csv", "compare_errors.png", "compare_torques.png",
                 "compare_trajectories.png", "compare_attack_estimates.png",
                 "secure/result.nc", "dsc-rbfn/result.nc", "secure/scenario.toml"):  # fmt: skip
        assert (out / name).is_file(), name
    df = pd.read_csv(out / "metrics.csv", dtype={"robot": str})
    assert len(df) == 2 * (4 + 2)
    assert set(df.robot) == {"1", "2", "3", "4", "mean", "max"}
    report = (out / "report.md").read_text()
    assert "## Findings" in report and "a_hat_v" in report and "compare_errors.png" in report


@pytest.mark.slow
def test_runs_share_the_attack_and_differ_in_controller(compared):
    out, _ = compared
    a, b = load(out / "secure" / "result.nc"), load(out / "dsc-rbfn" / "result.nc")
    assert (a.attack_v.values[:, 1:] == b.attack_v.values[:, 1:]).all()
    assert 'kind = "dsc-rbfn"' in b.attrs["scenario"] and 'kind = "secure"' in a.attrs["scenario"]
    assert (b.a_hat_v.sel(robot=[1, 2, 3, 4]) == 0).all()


@pytest.mark.slow
def test_attack_compensation_earns_its_keep(compared):
    """Measured (30 s, t >= 10 s, mean over followers): RMS e1 secure 0.0093 m against
    dsc-rbfn 0.30 m (32x), RMS e2 0.0155 against 0.153 rad (10x). Asserted: at least 5x."""
    out, _ = compared
    df = pd.read_csv(out / "metrics.csv", dtype={"robot": str}).set_index(["controller", "robot"])
    sec, raw = df.loc[("secure", "mean")], df.loc[("dsc-rbfn", "mean")]
    assert raw.rms_e1 > 5 * sec.rms_e1, (raw.rms_e1, sec.rms_e1)
    assert raw.rms_e2 > 5 * sec.rms_e2, (raw.rms_e2, sec.rms_e2)
    assert sec.a_hat_v_ratio > 1.0  # the estimate overshoots the true bound (docs/findings.md)


def test_the_comparison_is_a_one_axis_sweep_that_clears_per_robot_tables():
    scn = load_scenario("paper-sine", ["robots[3].controller={k1=7.0}"])
    plan = controller_plan(scn, ["secure", "kinematic"])
    assert plan.grid_keys == ("controller",) and plan.n_runs == 2
    assert plan.spec.set == ["robots[3].controller={}"]
    for run, kind in enumerate(("secure", "kinematic")):
        again = run_scenario(plan, run)
        assert {again.controller_for(r).kind for r in (1, 2, 3, 4)} == {kind}
        assert again.controller_for(3) == again.controller_for(1)  # robot 3's k1 is gone


def test_compare_rejects_unknown_kind(tmp_path):
    r = CliRunner().invoke(app, ["compare", "paper-sine", "--controllers", "secure,pid",
                                 "--out", str(tmp_path)])  # fmt: skip
    assert r.exit_code == 2
    assert "'pid'" in r.stderr and "sliding-mode" in r.stderr


@pytest.mark.slow
def test_findings_say_undetermined_when_no_window_resolves_chattering(compared):
    from phalanx.analysis._report import findings

    out, _ = compared
    frame = pd.read_csv(out / "metrics.csv", dtype={"robot": str})
    results = {k: load(out / k / "result.nc") for k in ("secure", "dsc-rbfn")}
    assert "undetermined" not in findings(results, frame, 10.0)
    frame["hf_tau"] = float("nan")  # what a window shorter than 1 s gives
    text = findings(results, frame, 29.5)
    assert "undetermined" in text and "No follower chatters" not in text
