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
    assert "undetermined" not in findings(results, frame, "10:")
    frame["hf_tau"] = float("nan")  # what a window shorter than 2 s gives
    text = findings(results, frame, "29.5:")
    assert "secure: undetermined, window 0.5 s too short for a spectrum below 1 Hz" in text
    assert "none (" not in text and "nan" not in text.lower()


@pytest.mark.slow
def test_the_paper_s_findings_and_files_carry_the_window(compared):
    """The paper's scenario (30 s): its gains recognised, every claim measured over the
    paper's window, which metrics.csv records."""
    out, _ = compared
    report = (out / "report.md").read_text()
    text = report.split("## Findings")[1].split("##")[0]
    assert "nan" not in report.lower()
    assert "Attack-bound estimates of secure with the paper's gains: a_hat_v overshoots" in text
    assert "over the window t >= 10 s (the paper's window)" in text
    assert "dsc-rbfn: RMS e1" in text and "x secure's" in text
    df = pd.read_csv(out / "metrics.csv", dtype={"robot": str})
    assert list(df.columns[:5]) == ["controller", "robot", "status", "window_start", "window_end"]
    assert set(df.window_start) == {10.0} and set(df.window_end) == {30.0}


def test_compare_keeps_the_scenario_s_gains_for_its_own_kind_only():
    from phalanx.sweep._compare import controller_table

    scn = load_scenario("paper-sine", ["controller.k1=7.0", "controller.gamma_v=2.0"])
    own = controller_table(scn, "secure")
    assert own["kind"] == "secure" and own["k1"] == 7.0 and own["gamma_v"] == 2.0
    assert controller_table(scn, "kinematic") == {"kind": "kinematic"}
    assert controller_table(scn, "dsc-rbfn") == {"kind": "dsc-rbfn"}


def test_compare_refuses_a_bad_window_before_simulating(tmp_path):
    import phalanx as px

    scn = load_scenario("paper-sine", ["sim.t_final=5"])
    with pytest.raises(px.ResultError, match=r"'10:'.*outside the run.*\[0, 5\] s"):
        px.compare(scn, ["secure"], window="10:", out=tmp_path)
    assert not (tmp_path / "secure").exists()
