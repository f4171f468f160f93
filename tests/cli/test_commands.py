"""`validate`, `scenarios`, `sweeps` (and `sweep` of a bundled name), the help, the controller
kinds, and the persistent compilation cache of a real run."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib

import pytest
import typer

from phalanx.cli._commands import app
from phalanx.scenario._load import bundled_dir, load_scenario, validate_scenario
from phalanx.sweep._spec import bundled_sweep_names, bundled_sweep_text, is_sweep_text

from .helpers import (
    assert_bad_input,
    invoke,
)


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


# --------------------------------------------------------------------- sweeps
def test_sweeps_lists_the_bundled_names(runner):
    result = invoke(runner, "sweeps")
    assert result.exit_code == 0
    assert set(bundled_sweep_names()) >= {"paper-mc", "paper-gains", "hardened-mc"}
    for name in bundled_sweep_names():
        assert name in result.stdout
    assert "k1 x gamma_v grid" in result.stdout  # the descriptions


def test_sweeps_show_prints_the_sweep_file(runner):
    result = invoke(runner, "sweeps", "--show", "paper-mc")
    assert result.exit_code == 0
    assert result.stdout == bundled_sweep_text("paper-mc")
    assert is_sweep_text(result.stdout)


def test_sweeps_show_unknown_name(runner):
    assert_bad_input(
        invoke(runner, "sweeps", "--show", "paper-mcc"), "'paper-mcc'", "did you mean 'paper-mc'?"
    )


@pytest.mark.parametrize(
    ("name", "fragment"),
    [
        ("nosuch", "no such sweep file, and not a bundled sweep"),
        ("sweeps/paper-mc.toml", "did you mean 'paper-mc'?"),
        ("paper-sine", "is a bundled scenario, not a sweep"),
    ],
)
def test_sweep_of_an_unknown_name_names_the_bundled_sweeps(runner, tmp_path, name, fragment):
    out = tmp_path / "store"
    result = invoke(runner, "sweep", name, "--out", str(out))
    assert_bad_input(result, f"'{name}'", fragment, *bundled_sweep_names())
    assert not out.exists()


def test_sweep_dry_run_and_validate_of_a_bundled_name_in_any_folder(runner, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = invoke(runner, "sweep", "paper-gains", "--dry-run", "--out", "gains")
    assert result.exit_code == 0, (result.output, result.exception)
    assert result.stdout.startswith("paper-gains: 9 grid cell(s) x 1 sample(s) = 9 run(s)")
    result = invoke(runner, "validate", "paper-gains", "paper-sine")
    assert result.exit_code == 0, (result.output, result.exception)
    assert result.stdout.splitlines() == ["paper-gains: ok", "paper-sine: ok"]
    assert not list(tmp_path.iterdir())  # a dry run writes nothing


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


def test_compare_help_names_every_controller_phalanx_ships():
    from phalanx._registry import controllers

    own = [n for n in controllers.names() if controllers.get(n).origin == "phalanx"]
    assert "secure-hardened" in own
    command = typer.main.get_command(app).commands["compare"]
    text = next(p.help for p in command.params if p.name == "controllers")
    for kind in own:
        assert f" {kind}," in text, kind


def test_no_arguments_shows_help(runner):
    result = invoke(runner)
    assert "run" in result.output and "validate" in result.output
    assert "Traceback" not in result.output


# --------------------------------------------------------------------- metrics, compare (issue 4)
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


@pytest.mark.slow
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
