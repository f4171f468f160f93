"""The synthesis on a short horizon: gradients of every objective with respect to the attack
parameters equal central finite differences, the found attack replays with the same objective,
an interrupted synthesis resumes to the same history, and the command line writes what it
promises (or refuses bad input in one line).

Fixed steps (rk4) make the run the same smooth function of z for every z, so the gradient and
the finite difference agree to the difference's accuracy (tests/sim/test_gradients.py)."""

from __future__ import annotations

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import xarray as xr

import phalanx as px
from phalanx.attack._objective import make_objective, trace_of_dataset
from phalanx.attack._synthesize import OptimiserOptions, optimise, setup_problem

pytestmark = pytest.mark.slow  # reverse-mode compilation through diffrax: ~1-2 min

jax.config.update("jax_enable_x64", True)
T = 0.4
OVERRIDES = {"sim.t_final": T, "controller.rbf.levels": [-1.0, 1.0], "sim.solver": "rk4",
             "sim.dt": 2e-3, "sim.sample_rate": 50.0}  # fmt: skip
SET = [f"--set={k}={v!r}" if isinstance(v, str) else f"--set={k}={v}" for k, v in OVERRIDES.items()]


@pytest.fixture(scope="module")
def problem():
    scn = px.load_scenario("paper-sine", set=OVERRIDES)
    return setup_problem(scn, objective_window=(0.1, T), knot_spacing=0.1)


def _score(problem, z):
    trace, _ = problem.rollout(problem.signals(z))
    return problem.objective(trace)


@pytest.mark.parametrize("name", ["rms_e1", "rms_e2", "ise_e1", "max_e1", "exit_time"])
def test_gradient_equals_central_finite_differences(problem, name):
    trace, _ = problem.rollout(problem.signals(jnp.zeros(problem.shape)))
    options = {}
    if name == "exit_time":  # a band the errors cross inside the window, a soft sigmoid
        e = np.max(np.abs(np.asarray(trace.e1)), axis=1)
        band = float(np.median(e[5:]))
        options = {"band": band, "softness": 0.2 * band}
    objective = make_objective(name, 0.1, T, **options)
    p = dataclasses.replace(problem, objective=objective)
    rng = np.random.default_rng(3)
    z = jnp.asarray(rng.normal(0.0, 0.5, p.shape))
    d = jnp.asarray(rng.normal(0.0, 1.0, p.shape))
    _, grad, status, _ = p.loss_and_grad(z)
    assert bool(np.all(np.asarray(status.successful)))
    directional = float(jnp.sum(grad * d)) * -objective.sense  # loss = -sense x objective
    h = 1e-5
    fd = float(_score(p, z + h * d) - _score(p, z - h * d)) / (2 * h)
    assert abs(fd) > 1e-8  # the attack matters, so the comparison means something
    assert directional == pytest.approx(fd, rel=1e-5)


def test_synthesis_replays_and_resumes_to_the_same_history(problem, tmp_path):
    options = OptimiserOptions(iterations=3, restarts=2, seed=5)
    full = optimise(problem, options, checkpoint=tmp_path / "full.nc")
    # the found attack is a complete scenario that a plain run scores the same
    path = tmp_path / "attack.toml"
    path.write_text(full.to_toml())
    replay = px.simulate(px.load_scenario(path))
    value = float(problem.objective(trace_of_dataset(replay)))
    assert full.value is not None and value == pytest.approx(full.value, rel=1e-9, abs=0.0)
    assert full.value >= np.nanmax(full.history.objective.values) * (1 - 1e-3)
    assert full.evaluations == 6

    class Stop(Exception):
        pass

    def stop_after_four(it):
        if it.restart == 1 and it.iteration == 0:
            raise Stop

    with pytest.raises(Stop):
        optimise(problem, options, checkpoint=tmp_path / "cut.nc", on_iteration=stop_after_four)
    cut = xr.open_dataset(tmp_path / "cut.nc", engine="h5netcdf").load()
    assert list(cut.iterations_done.values) == [3, 1]
    resumed = optimise(problem, options, checkpoint=tmp_path / "cut.nc", resume=True)
    for var in ("objective", "gradient_norm", "best_z", "z"):
        np.testing.assert_array_equal(resumed.history[var].values, full.history[var].values)
    assert resumed.value == full.value
    # a checkpoint of another problem is refused
    other = OptimiserOptions(iterations=3, restarts=2, seed=6)
    with pytest.raises(px.AttackError, match="another problem"):
        optimise(problem, other, checkpoint=tmp_path / "cut.nc", resume=True)


def test_the_command_writes_a_replayable_attack(tmp_path):
    from typer.testing import CliRunner

    from phalanx.cli._commands import app

    runner = CliRunner()
    out = tmp_path / "worst"
    args = ["attack", "paper-sine", "--out", str(out), *SET, "--objective-window", f"0.1:{T}",
            "--knot-spacing", "0.1", "--iterations", "2", "--restarts", "1",
            "--sine-frequencies", "2", "--sine-phases", "2", "-q"]  # fmt: skip
    result = runner.invoke(app, args)
    assert result.exit_code == 0, (result.output, result.exception)
    names = ("attack.toml", "attack.nc", "report.md", "secure/fig_attack.png",
             "secure/fig_errors.png", "secure/fig_history.png", "secure/checkpoint.nc")  # fmt: skip
    for name in names:
        assert (out / name).is_file(), name
    report = (out / "report.md").read_text()
    for row in ("found (synthesis)", "best sinusoid", "random search", "scenario's attack"):
        assert f"| secure | {row} |" in report
    history = xr.open_dataset(out / "attack.nc", engine="h5netcdf")
    run = runner.invoke(app, ["run", str(out / "attack.toml"), "--out", str(tmp_path / "replay"),
                              "--lossless", "--no-figures", "-q"])  # fmt: skip
    assert run.exit_code == 0, run.output
    ds = px.open_result(tmp_path / "replay" / "result.nc")
    value = float(make_objective("rms_e1", 0.1, T)(trace_of_dataset(ds)))
    assert value == pytest.approx(float(history.attrs["value"]), rel=1e-9, abs=0.0)
    # the runs under each attack are kept, and `phalanx report` of the folder shows them
    found = px.open_result(out / "secure" / "found.nc")
    assert float(make_objective("rms_e1", 0.1, T)(trace_of_dataset(found))) == pytest.approx(
        value, rel=1e-6
    )
    html = runner.invoke(app, ["report", str(out), "-q"])
    assert html.exit_code == 0, html.output
    page = (out / "report.html").read_text()
    for name in ("secure: found", "secure: best sinusoid", "secure: scenario", "worst-case",
                 "secure, found (synthesis): ", "secure, best sinusoid: "):  # fmt: skip
        assert name in page, name
    (out / "secure" / "scenario.nc").unlink()
    older = runner.invoke(app, ["report", str(out), "-q"])
    assert older.exit_code == 2 and "scenario.nc" in older.stderr, older.output
    # --resume continues the checkpoint: nothing is left to do, the same attack comes out
    again = runner.invoke(app, [*args[:-1], "--resume"])  # with its progress bars
    assert again.exit_code == 0, again.output
    assert (out / "attack.toml").read_text() == (out / "secure" / "attack.toml").read_text()
    draws = re.search(r"best of (\d+) draws", (out / "report.md").read_text()).group(1)
    assert re.search(rf"secure: random search .* {draws}/{draws} ", again.output), again.output


@pytest.mark.parametrize(
    ("extra", "fragment"),
    [
        (["--budget", "v=-1"], "must be positive"),
        (["--links", "9->4"], "no link 9 -> 4"),
        (["--controllers", "secure,nope"], "unknown kind 'nope'"),
        (["--objective", "rms"], "unknown 'rms'"),
        (["--window", "5"], "is not 'T0:T1'"),
        (["--follower", "0"], "not a follower"),
        (["--iterations", "0"], "iterations = 0"),
        (["--sine-band", "5:1"], "is not 'LO:HI'"),
        (["--horizon", "-2"], "horizon = -2.0"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, extra, fragment):
    from typer.testing import CliRunner

    from phalanx.cli._commands import app

    result = CliRunner().invoke(app, ["attack", "paper-sine", "--out", str(tmp_path), *SET,
                                      *extra])  # fmt: skip
    assert result.exit_code == 2, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert fragment in lines[0]


def test_warm_start_sinusoid_starts_the_first_restart_at_the_best_sinusoid(problem):
    from phalanx.attack._baselines import best_sinusoid, warm_start_from

    sinusoid = best_sinusoid(problem)  # the grid `phalanx attack` searches: 12 x 4
    assert sinusoid.value is not None
    z = warm_start_from(problem, sinusoid)
    scn = px.load_scenario("paper-sine", set=OVERRIDES)
    kwargs = dict(objective_window=(0.1, T), knot_spacing=0.1, iterations=1, restarts=2)
    found = px.synthesize_attack(scn, warm_start="sinusoid", **kwargs)
    loss = float(problem.loss_and_grad(jnp.asarray(z))[0])
    first = found.history.objective.values[:, 0]
    assert first[0] == pytest.approx(-loss, rel=1e-12)  # restart 0 began at the fitted sinusoid
    assert first[1] != pytest.approx(first[0], rel=1e-6)  # restart 1 at random
    given = px.synthesize_attack(scn, warm_start=z, **kwargs)
    assert given.history.objective.values[0, 0] == first[0]
    with pytest.raises(px.AttackError, match="shape"):
        px.synthesize_attack(scn, warm_start=np.zeros(3), **kwargs)
    with pytest.raises(px.AttackError, match="unknown 'cosine'"):
        px.synthesize_attack(scn, warm_start="cosine", **kwargs)


def test_the_figures_are_drawn_when_the_found_attack_breaks_the_run(problem, tmp_path):
    """A found attack whose run broke has fewer samples than the scenario's own run: the
    figures draw each run on its own times (it crashed the command after a full search)."""
    import dataclasses as dc

    from phalanx.attack._baselines import Baseline
    from phalanx.attack._report import write_figures
    from phalanx.attack._study import ControllerStudy

    found = optimise(problem, OptimiserOptions(iterations=1, restarts=1, seed=2))
    broken = found.dataset.isel(time=slice(0, -4))
    base = Baseline("scenario", 0.01, None, "", np.array([0.01]))
    study = ControllerStudy("secure", dc.replace(found, dataset=broken), base, base, base,
                            {"found": broken, "best sinusoid": found.dataset,
                             "scenario": found.dataset})  # fmt: skip
    paths = write_figures(tmp_path, study)
    assert [p.name for p in paths] == ["fig_attack.png", "fig_errors.png", "fig_history.png"]


def test_the_ranking_puts_a_formation_that_any_attack_breaks_last():
    """A controller whose best sinusoid (or an iterate of the search) breaks the formation is
    not ranked best on its found attack's finite value (it was, on paper-sine at 100 Hz)."""
    from types import SimpleNamespace as NS

    from phalanx.attack._report import _rank_key, _worst_known

    def study(kind, found, sine_broke=None, iterate_broke=np.nan):
        history = xr.Dataset({"broke_at": (("restart", "iteration"), [[np.nan, iterate_broke]])})
        synthesis = NS(value=found, history=history, objective=NS(sense=1.0))
        return NS(kind=kind, synthesis=synthesis, own=NS(value=0.01),
                  sinusoid=NS(name="best sinusoid", value=None if sine_broke else 0.05,
                              broke_at=sine_broke),
                  random=NS(name="random search", value=0.2, broke_at=None))  # fmt: skip

    holds, sine_breaks = study("a", 0.1), study("b", 0.09, sine_broke=75.2)
    iterate_breaks = study("c", 0.3, iterate_broke=40.0)
    assert _worst_known(holds) == ("random search", 0.2, None)
    assert _worst_known(sine_breaks) == ("best sinusoid", None, 75.2)
    assert _worst_known(iterate_breaks) == ("an iterate of the search", None, 40.0)
    ranked = sorted([iterate_breaks, sine_breaks, holds], key=_rank_key)
    assert [s.kind for s in ranked] == ["a", "b", "c"]
