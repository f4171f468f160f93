"""The `phalanx` command line: outputs of `run`, reproducibility, exit codes and messages.

In-process (typer's CliRunner) for speed; one real subprocess checks that bad input gives no
traceback. Every run reuses the compiled program of tests/test_results.py (paper-sine, 0.5 s at
100 Hz): the metrics run is 12 s at 4 Hz, which has the same chunk shapes.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from phalanx.cli._commands import app
from phalanx.io._results import load
from phalanx.scenario._load import bundled_dir, load_scenario, validate_scenario

FIGURES = (
    "fig3_trajectories.png",
    "fig4_formation_errors.png",
    "fig5_torques.png",
    "fig6_attack_estimates.png",
    "fig7_rbf_outputs.png",
)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SHORT = ["--set", "sim.t_final=0.5"]
# The metrics table covers t >= 10 s, so a run that prints one must reach past 10 s.
LONG = ["--set", "sim.t_final=12", "--set", "sim.sample_rate=4"]
TABLE_HEADERS = ("robot", "leader", "RMS |e1|", "max |e1|", "RMS |e2|", "max |e2|", "peak |tau|")


@pytest.fixture(scope="module")
def runner():
    return CliRunner()


def invoke(runner, *args: str):
    return runner.invoke(app, list(args), env={"COLUMNS": "120"})


def assert_bad_input(result, *fragments: str):
    """Exit 2, one clear line on stderr naming the problem, no traceback."""
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ")
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    assert "Traceback" not in result.output


def arrays_equal_bitwise(a, b) -> None:
    assert set(a.variables) == set(b.variables)
    for name in a.variables:
        x, y = a[name].values, b[name].values
        assert x.dtype == y.dtype, name
        assert x.shape == y.shape, name
        if x.dtype.kind == "f":
            np.testing.assert_array_equal(x.view(np.uint64), y.view(np.uint64), err_msg=name)
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)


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
    assert "paper-sine: per-follower metrics (t >= 10 s)" in out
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
    np.testing.assert_array_equal(ds.time.values, np.arange(49) / 4.0)
    assert ds.robot.values.tolist() == [0, 1, 2, 3, 4]


def test_run_writes_the_resolved_scenario(long_run):
    out, _ = long_run
    text = (out / "scenario.toml").read_text()
    written = load_scenario(str(out / "scenario.toml"))
    assert written == load_scenario("paper-sine", ["sim.t_final=12", "sim.sample_rate=4"])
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


# --------------------------------------------------------------------- run: bad input
@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (["paper-sin"], ["paper-sin", "unknown scenario", "did you mean 'paper-sine'"]),
        (["paper-sine", "--set", "sim.t_finl=0.5"], ["sim.t_finl", "did you mean 't_final'"]),
        (["paper-sine", "--set", "controller.k1=fast"], ["controller.k1", "valid number"]),
        (["paper-sine", "--set", "robots[0].pose=[0, 0]"], ["robots[0].pose", "at least 3"]),
        (["paper-sine", "--set", "sim.t_final=-1"], ["sim.t_final", "greater than 0"]),
        (["paper-sine", "--set", "controller.k1"], ["--set expects key=value", "controller.k1"]),
        (["paper-sine", "--set", "formation.edges[7].l_d=1"], ["formation.edges[7]", "range"]),
    ],
    ids=[
        "unknown-name",
        "unknown-key",
        "wrong-type",
        "wrong-length",
        "non-positive",
        "no-equals",
        "bad-index",
    ],
)
def test_run_bad_input(runner, tmp_path, args, fragments):
    out = tmp_path / "out"
    result = invoke(runner, "run", *args, "--out", str(out))
    assert_bad_input(result, *fragments)
    assert not out.exists()  # nothing is written for a scenario that does not load


def test_run_bad_file_names_the_file(runner, tmp_path):
    path = tmp_path / "mine.toml"
    text = (bundled_dir() / "paper-sine.toml").read_text().replace("k2 = 5.0", "k2 = nan")
    path.write_text(text)
    result = invoke(runner, "run", str(path), "--out", str(tmp_path / "out"))
    assert_bad_input(result, f"{path}: controller.k2", "finite")


def test_run_output_folder_under_a_regular_file(runner, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    target = blocker / "out"
    result = invoke(runner, "run", "paper-sine", "--out", str(target), *SHORT)
    assert_bad_input(result, "output folder", str(target), "not writable")


def test_run_output_folder_is_a_regular_file(runner, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("keep me")
    result = invoke(runner, "run", "paper-sine", "--out", str(blocker), *SHORT)
    assert_bad_input(result, "output folder", str(blocker))
    assert blocker.read_text() == "keep me"


def test_bad_input_in_a_real_process_has_no_traceback(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "phalanx.cli",
            "run",
            "paper-sin",
            "--set",
            "sim.t_final=0.5",
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "paper-sin" in lines[0] and "did you mean 'paper-sine'" in lines[0]
    assert proc.stdout == ""


# --------------------------------------------------------------------- run: numerical failure
@pytest.fixture(scope="module")
def failed_run(runner, tmp_path_factory):
    out = tmp_path_factory.mktemp("failed") / "out"
    result = invoke(
        runner, "run", "paper-sine", "--out", str(out), *SHORT, "--set", "sim.max_speed=0.01", "-q"
    )
    return out, result


def test_numerical_failure_still_writes_a_failed_result(failed_run):
    out, _ = failed_run
    ds = load(out / "result.nc")
    assert ds.attrs["status"] == "failed"
    failure = ds.attrs["failure"]
    assert failure.startswith("robot ")
    assert "speed" in failure
    assert "at t = 0.0010 s" in failure
    assert ds.sizes["time"] >= 1
    assert ds.time.values[-1] <= 0.001
    assert (out / "scenario.toml").is_file()


def test_numerical_failure_exits_1_naming_robot_quantity_time(failed_run):
    _, result = failed_run
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.exit_code == 1
    assert "Traceback" not in result.output
    message = result.stderr.strip().splitlines()[-1]
    assert message.startswith("error: paper-sine: run stopped")
    assert "robot " in message and "speed" in message and "t = 0.0010 s" in message
    assert "result.nc" in message


# --------------------------------------------------------------------- validate
def test_validate_bundled_names(runner):
    result = invoke(runner, "validate", "paper-sine", "paper-impulse")
    assert result.exit_code == 0, (result.output, result.exception)
    assert result.stdout.splitlines() == ["paper-sine: ok", "paper-impulse: ok"]


def test_validate_a_written_file(runner, tmp_path):
    path = tmp_path / "copy.toml"
    path.write_text((bundled_dir() / "paper-impulse.toml").read_text())
    result = invoke(runner, "validate", str(path))
    assert result.exit_code == 0
    assert result.stdout.strip() == f"{path}: ok"


def test_validate_bad_file_lists_every_problem(runner, tmp_path):
    bad = tmp_path / "bad.toml"
    text = (bundled_dir() / "paper-sine.toml").read_text()
    text = text.replace("t_final = 80.0", "t_finl = 80.0").replace("m_b = 30.0", "m_b = 0.0")
    bad.write_text(text)
    result = invoke(runner, "validate", "paper-sine", str(bad))
    assert result.exit_code == 2
    assert isinstance(result.exception, SystemExit)
    assert result.stdout.strip() == "paper-sine: ok"
    lines = result.stderr.strip().splitlines()
    assert any(line.startswith(f"{bad}: sim.t_finl: ") and "t_final" in line for line in lines)
    assert any(line.startswith(f"{bad}: robot_params.m_b: ") for line in lines)
    assert "Traceback" not in result.output


def test_validate_with_overrides(runner):
    result = invoke(runner, "validate", "paper-sine", "--set", "sim.t_final=-1")
    assert result.exit_code == 2
    assert "paper-sine: sim.t_final: " in result.stderr


# --------------------------------------------------------------------- scenarios
def test_scenarios_lists_the_bundled_names(runner):
    result = invoke(runner, "scenarios")
    assert result.exit_code == 0
    assert "paper-sine" in result.stdout
    assert "paper-impulse" in result.stdout
    assert "impulse attacks" in result.stdout  # the descriptions


def test_scenarios_show_prints_valid_toml(runner):
    result = invoke(runner, "scenarios", "--show", "paper-sine")
    assert result.exit_code == 0
    assert result.stdout == (bundled_dir() / "paper-sine.toml").read_text()
    data = tomllib.loads(result.stdout)
    assert validate_scenario(data) == load_scenario("paper-sine")


def test_scenarios_show_unknown_name(runner):
    assert_bad_input(invoke(runner, "scenarios", "--show", "paper-cosine"), "paper-cosine")


# --------------------------------------------------------------------- help
def test_run_help_documents_every_option(runner):
    result = invoke(runner, "run", "--help")
    assert result.exit_code == 0
    text = result.stdout
    command = typer.main.get_command(app).commands["run"]
    for param in command.params:
        if param.param_type_name == "option":
            assert param.help, f"{param.name} has no help text"
            for flag in (*param.opts, *param.secondary_opts):
                assert flag in text, flag
        else:
            assert param.name.upper() in text.upper()
    for fragment in (
        "--out",
        "-o",
        "--set",
        "--figures",
        "--no-figures",
        "--quiet",
        "-q",
        "key=value",
        "Repeatable",
        "result.nc",
    ):
        assert fragment in text, fragment


def test_no_arguments_shows_help(runner):
    result = invoke(runner)
    assert "run" in result.output and "validate" in result.output
    assert "Traceback" not in result.output


# --------------------------------------------------------------------- metrics, compare (issue 4)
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


@pytest.mark.parametrize("kind", ["kinematic", "exact-model", "sliding-mode", "dsc-rbfn"])
def test_validate_every_controller_kind_by_set(runner, kind):
    result = invoke(runner, "validate", "paper-sine", "--set", f'controller={{kind="{kind}"}}')
    assert result.exit_code == 0, result.output
    assert result.stdout.strip() == "paper-sine: ok"


def test_validate_bad_baseline_gains_name_the_key_path(runner):
    result = invoke(
        runner, "validate", "paper-sine",
        "--set", 'robots[2].controller={kind="sliding-mode", phi_s=-1}',
    )  # fmt: skip
    assert result.exit_code == 2
    assert "paper-sine: robots[2].controller.phi_s: Input should be greater than 0" in result.stderr


def test_a_real_run_puts_the_solver_in_the_persistent_cache(tmp_path):
    """The console script sets EQX_ON_ERROR before equinox is imported, so the compiled solve
    has no host callbacks and JAX writes it to the persistent cache (a second run loads it)."""
    cache = tmp_path / "cache"
    env = {k: v for k, v in os.environ.items() if k != "EQX_ON_ERROR"}
    env["PHALANX_CACHE_DIR"] = str(cache)
    cmd = [sys.executable, "-m", "phalanx.cli", "run", "paper-sine", "--set", "sim.t_final=0.2",
           "--no-figures", "--out", str(tmp_path / "out")]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=tmp_path, env=env)
    assert proc.returncode == 0, proc.stderr
    assert list(cache.glob("jit_solve_chunk-*")), sorted(p.name for p in cache.iterdir())[:20]
