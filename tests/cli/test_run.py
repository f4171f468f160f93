"""`phalanx run` and `phalanx metrics` on a good scenario: outputs, the table, the written
scenario re-running bit for bit. In-process (typer's CliRunner); the metrics run is 12 s at
12.5 Hz (the table covers its second half), whose chunks of 4 s hold 51 samples at most, as
the 0.5 s run at 100 Hz: both share one compiled program."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from phalanx.cli._commands import app
from phalanx.io._results import load
from phalanx.scenario._load import load_scenario

from .helpers import (
    FIGURES,
    LONG,
    PNG_SIGNATURE,
    SHORT,
    TABLE_HEADERS,
    arrays_equal_bitwise,
    assert_bad_input,
    invoke,
)


# --------------------------------------------------------------------- run: the happy path
@pytest.fixture(scope="module")
def long_run(runner, tmp_path_factory):
    out = tmp_path_factory.mktemp("long") / "out"  # does not exist yet: run creates it
    result = invoke(runner, "run", "paper-sine", "--out", str(out), *LONG, "--quiet")
    return out, result


def test_run_short_horizon(runner, tmp_path):
    out = tmp_path / "out"
    result = invoke(runner, "run", "paper-sine", "--out", str(out), *SHORT, "-q")
    assert result.exit_code == 0, result.exception
    for name in ("result.nc", "scenario.toml", *FIGURES):
        assert (out / name).is_file(), name
    for header in TABLE_HEADERS:
        assert header in result.stdout
    assert load(out / "result.nc").attrs["status"] == "ok"


def test_run_exits_0_and_writes_everything(long_run):
    out, result = long_run
    assert result.exit_code == 0, (result.output, result.exception)
    assert (out / "result.nc").is_file()
    assert (out / "scenario.toml").is_file()
    for name in FIGURES:
        path = out / name
        assert path.is_file(), name
        assert path.read_bytes()[:8] == PNG_SIGNATURE, name
        assert path.stat().st_size > 10_000, name
    assert not list(out.glob("*.partial"))
    assert not list(out.glob(".phalanx-write-test*"))


def test_run_prints_the_metrics_table(long_run):
    _, result = long_run
    out = result.stdout
    assert "paper-sine: per-follower metrics, t in [6, 12] s (second half of a 12 s run)" in out
    for header in TABLE_HEADERS:
        assert header in out, header
    rows = [line for line in out.splitlines() if line.startswith("│")]
    assert [line.split("│")[1].strip() for line in rows] == ["1", "2", "3", "4"]
    assert [line.split("│")[2].strip() for line in rows] == ["0", "0", "1", "2"]
    for line in rows:
        cells = [c.strip() for c in line.split("│")[3:-1]]
        assert len(cells) == 5
        assert all(np.isfinite(float(c)) for c in cells), cells
    assert "solver: tsit5" in out
    assert "wrote:" in out


def test_run_result_file(long_run):
    out, _ = long_run
    ds = load(out / "result.nc")
    assert ds.attrs["status"] == "ok"
    assert ds.attrs["failure"] == ""
    assert ds.attrs["t_final"] == 12.0
    assert ds.time.values[-1] == 12.0
    np.testing.assert_array_equal(ds.time.values, np.arange(151) / 12.5)
    assert ds.robot.values.tolist() == [0, 1, 2, 3, 4]


def test_run_writes_the_resolved_scenario(long_run):
    out, _ = long_run
    text = (out / "scenario.toml").read_text()
    written = load_scenario(str(out / "scenario.toml"))
    assert written == load_scenario("paper-sine", ["sim.t_final=12", "sim.sample_rate=12.5"])
    data = tomllib.loads(text)
    assert data["sim"]["t_final"] == 12.0
    assert data["sim"]["max_speed"] == 50.0  # defaults are written out too
    assert load(out / "result.nc").attrs["scenario"] == text


def test_rerunning_the_written_scenario_is_bit_for_bit(runner, long_run, tmp_path):
    out, first = long_run
    assert first.exit_code == 0
    again = tmp_path / "again"
    result = invoke(
        runner, "run", str(out / "scenario.toml"), "--out", str(again), "-q", "--no-figures"
    )
    assert result.exit_code == 0, (result.output, result.exception)
    assert not list(again.glob("*.png"))  # --no-figures
    a, b = load(out / "result.nc"), load(again / "result.nc")
    arrays_equal_bitwise(a, b)
    for key in a.attrs.keys() - {"created"}:
        assert a.attrs[key] == b.attrs[key], key
    assert (again / "scenario.toml").read_text() == (out / "scenario.toml").read_text()


def test_metrics_command_prints_the_table(runner, long_run):
    out, _ = long_run
    result = invoke(runner, "metrics", str(out / "result.nc"))
    assert result.exit_code == 0, (result.output, result.exception)
    assert "paper-sine (ok)" in result.stdout
    for header in TABLE_HEADERS:
        assert header in result.stdout
    # the same numbers as printed by `run`
    rows = [line for line in result.stdout.splitlines() if line.startswith("│")]
    run_rows = [line for line in long_run[1].stdout.splitlines() if line.startswith("│")]
    cells = [[c.strip() for c in r.split("│")[1:-1]] for r in rows]
    run_cells = [[c.strip() for c in r.split("│")[1:-1]] for r in run_rows]
    assert cells == run_cells


def test_metrics_of_a_missing_file(runner, tmp_path):
    assert_bad_input(invoke(runner, "metrics", str(tmp_path / "none.nc")), "no such result file")


def test_metrics_of_a_file_that_is_not_a_result(runner, tmp_path):
    path = tmp_path / "x.nc"
    path.write_text("not netcdf")
    assert_bad_input(invoke(runner, "metrics", str(path)), "x.nc", "not a phalanx result")


def test_metrics_command_prints_the_extended_metrics(runner, long_run):
    out, _ = long_run
    result = runner.invoke(app, ["metrics", str(out / "result.nc")], env={"COLUMNS": "400"})
    assert result.exit_code == 0, (result.output, result.exception)
    for header in ("IAE e1", "ITAE e2", "settling e1", "ult. bound e2", "effort", "TV(tau)/s",
                   "HF power tau", "a_hat_v / bound"):  # fmt: skip
        assert header in result.stdout, header
    lines = result.stdout.splitlines()
    assert any(line.strip().startswith("mean") for line in lines)
    assert any(line.strip().startswith("max") for line in lines)
