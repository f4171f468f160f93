"""The synthesis on the scenario's own digital loop (`sim.control_rate`): its gradient equals
central finite differences with noisy sensors, motor lags and a lossy delayed network; the
gradient program's objective is the value `simulate` gives; a truncated horizon leaves the
gradient of every later attack exact; and `phalanx attack` of a sampled scenario scores every
row of its report on the sampled loop."""

from __future__ import annotations

import dataclasses
import math
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import phalanx as px
from phalanx.attack._baselines import sinusoid_signals
from phalanx.attack._objective import make_objective, trace_of_dataset
from phalanx.attack._rollout import GradientOptions
from phalanx.attack._sampled_rollout import SampledRollout, residual_bytes
from phalanx.attack._synthesize import setup_problem
from phalanx.sim import run_event_table

pytestmark = pytest.mark.slow  # reverse-mode compilation of the event scan: ~30 s

jax.config.update("jax_enable_x64", True)
T = 0.6
HARDWARE = {
    "sim.t_final": T, "controller.rbf.levels": [-1.0, 1.0], "sim.sample_rate": 50.0,
    "sim.control_rate": 50.0, "sensors.noise.l": 0.01, "sensors.noise.phi": 0.002,
    "sensors.noise.theta": 0.005, "network.delay": 0.03, "network.loss": 0.2,
    "actuators.motor_lag": 0.02,
}  # fmt: skip


@pytest.fixture(scope="module")
def problem():
    scn = px.load_scenario("paper-sine", set=HARDWARE)
    return setup_problem(scn, objective_window=(0.1, T), knot_spacing=0.1)


def _score(problem, z):
    trace, status = problem.forward(problem.signals(z))
    assert not bool(np.any(np.asarray(status.stopped_by_guard)))
    return float(problem.objective(trace))


def test_the_problem_runs_on_the_sampled_loop(problem):
    assert isinstance(problem.rollout, SampledRollout)
    assert isinstance(problem.forward, SampledRollout)


@pytest.mark.parametrize("name", ["rms_e1", "max_e2", "ise_e1"])
def test_gradient_equals_central_finite_differences(problem, name):
    p = dataclasses.replace(problem, objective=make_objective(name, 0.1, T))
    rng = np.random.default_rng(11)
    z = jnp.asarray(rng.normal(0.0, 0.5, p.shape))
    d = jnp.asarray(rng.normal(0.0, 1.0, p.shape))
    loss, grad, status, _ = p.loss_and_grad(z)
    assert not bool(np.any(np.asarray(status.stopped_by_guard)))
    # the gradient program's objective is the one `simulate` computes
    assert -float(loss) == pytest.approx(_score(p, z), rel=1e-12)
    directional = -float(jnp.sum(grad * d))  # loss = -objective
    h = 1e-5
    fd = (_score(p, z + h * d) - _score(p, z - h * d)) / (2 * h)
    assert abs(fd) > 1e-8  # the attack matters, so the comparison means something
    assert directional == pytest.approx(fd, rel=1e-5)


def test_a_horizon_cuts_only_what_crosses_a_span(problem):
    """Attacks acting after the last span's start reach only its errors (causality): their
    gradient is exact under a horizon; earlier ones lose what crossed a span's start."""
    rng = np.random.default_rng(5)
    z = jnp.asarray(rng.normal(0.0, 0.5, problem.shape))
    exact = np.asarray(problem.loss_and_grad(z)[1])
    cut = dataclasses.replace(
        problem,
        rollout=SampledRollout(problem.built, problem.reach, GradientOptions(horizon=T / 2)),
    )
    truncated = np.asarray(cut.loss_and_grad(z)[1])
    plan = next(iter(cut.rollout._plans.values()))
    span_start = float(plan.rows[0][1, 0])  # the second span's first event time
    h, _ = problem.basis.layout(problem.reach)
    knots = problem.reach.t_start + h * (np.arange(problem.shape[1]) - 3.0)  # support starts
    later = knots >= span_start  # control points whose spline support begins after it
    assert later.any() and (~later).any()
    np.testing.assert_allclose(truncated[:, later], exact[:, later], rtol=1e-9, atol=1e-15)
    assert not np.allclose(truncated[:, ~later], exact[:, ~later], rtol=1e-3)
    # a horizon as long as the run is the exact gradient
    whole = dataclasses.replace(
        problem, rollout=SampledRollout(problem.built, problem.reach, GradientOptions(horizon=T))
    )
    np.testing.assert_allclose(np.asarray(whole.loss_and_grad(z)[1]), exact, rtol=1e-12)


def test_a_memory_bound_recomputes_spans_to_the_same_gradient(problem):
    z = jnp.asarray(np.random.default_rng(2).normal(0.0, 0.5, problem.shape))
    exact = problem.loss_and_grad(z)
    loop = problem.rollout.loop_with(problem.signals(z))
    plan = problem.rollout.plan(loop)
    per_event = residual_bytes(problem.rollout, loop, run_event_table(
        loop, problem.built.hardware, T, problem.built.sample_rate), plan.n_sub)  # fmt: skip
    assert not plan.checkpointed and per_event > 1000
    memory = GradientOptions(memory=plan.n_events * per_event / 4)  # a quarter of the run's
    small = dataclasses.replace(
        problem, rollout=SampledRollout(problem.built, problem.reach, memory)
    )
    bounded = small.loss_and_grad(z)
    plan = next(iter(small.rollout._plans.values()))
    n_spans, span = plan.rows[0].shape
    assert plan.checkpointed and n_spans >= 4  # spans, each recomputed in the backward sweep
    assert span * per_event <= memory.memory  # each within the bound
    assert float(bounded[0]) == pytest.approx(float(exact[0]), rel=1e-13)
    np.testing.assert_allclose(np.asarray(bounded[1]), np.asarray(exact[1]), rtol=1e-9)


def test_the_command_scores_every_row_on_the_sampled_loop(tmp_path):
    """The report's best-sinusoid row is what `simulate` gives that sinusoid's scenario."""
    from typer.testing import CliRunner

    from phalanx.cli._commands import app

    sets = [f"--set={k}={v}" for k, v in HARDWARE.items()]
    out = tmp_path / "worst"
    args = ["attack", "paper-sine", "--out", str(out), *sets, "--objective-window", f"0.1:{T}",
            "--knot-spacing", "0.1", "--iterations", "2", "--restarts", "1",
            "--sine-frequencies", "3", "--sine-phases", "2", "-q"]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, (result.output, result.exception)
    report = (out / "report.md").read_text()
    row = re.search(r"\| secure \| best sinusoid \| ([-0-9.e]+) \|.*?([0-9.e+-]+) Hz, phase "
                    r"([0-9.e+-]+) rad", report)  # fmt: skip
    assert row, report
    shown, frequency, phase = (float(g) for g in row.groups())
    problem = setup_problem(px.load_scenario("paper-sine", set=HARDWARE), controller="secure",
                            objective_window=(0.1, T), knot_spacing=0.1)  # fmt: skip
    best = min(
        (
            (abs(math.log(f / frequency)) + abs(p - phase), f, p)
            for f in np.geomspace(0.02, 5.0, 3)
            for p in 2 * np.pi * np.arange(2) / 2
        ),
    )  # the grid point the report rounds to 3 digits
    signals = sinusoid_signals(problem, best[1], best[2])
    tables = [{"kind": "sine", "amplitude": float(s.amplitude), "frequency": float(s.frequency),
               "phase": float(s.phase), "start": float(s.start), "end": float(s.end)}
              for s in signals]  # fmt: skip
    scn = problem.scenario_of_tables(tables)
    value = float(problem.objective(trace_of_dataset(px.simulate(scn))))
    assert value == pytest.approx(shown, rel=1e-3)  # the report prints 4 significant digits
    continuous = setup_problem(
        px.load_scenario("paper-sine", set={k: v for k, v in HARDWARE.items()
                                            if k.startswith(("sim.t_final", "controller"))}),
        controller="secure", objective_window=(0.1, T), knot_spacing=0.1,
    )  # fmt: skip
    elsewhere = continuous.evaluate_signals(sinusoid_signals(continuous, best[1], best[2]))[0]
    assert abs(elsewhere - value) > 1e-3 * abs(value)  # the engines differ: the row is not both
