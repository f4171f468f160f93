"""The engine is differentiable end to end: reverse-mode gradients through `solve_chunk` (the
plant, the network, the secure controller and diffrax's solve) equal central finite differences.

With fixed steps (rk4) the program is the same smooth function for every parameter value, so
the two agree to finite-difference accuracy. With adaptive steps the gradient is that of the
steps actually taken, while a finite difference also sees the step sizes move with the
parameter (at the scale of the tolerance): they agree only to about rtol / h."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import pytest

from phalanx.scenario._build import build
from phalanx.scenario._load import load_scenario
from phalanx.sim._simulate import solve_chunk

pytestmark = pytest.mark.slow  # reverse-mode compilation through diffrax: ~1 min a case

T = 0.3


@pytest.fixture(scope="module", params=["rk4", "tsit5"])
def problem(request):
    # {-1, 1}^6 = 64 RBF nodes instead of 729: the same code path, a smaller program to compile
    overrides = [f"sim.t_final={T}", "controller.rbf.levels=[-1, 1]", "sim.dt=2e-3"]
    built = build(load_scenario("paper-sine", [*overrides, f"sim.solver={request.param!r}"]))
    return built, jnp.linspace(0.0, T, 31), request.param


def _cost(built, ts, k1=None, mass_scale=None):
    loop = built.loop
    if k1 is not None:
        gains = lambda lp: lp.controllers[0].controller.gains.k1  # noqa: E731
        loop = eqx.tree_at(gains, loop, jnp.full_like(gains(loop), k1))
    if mass_scale is not None:
        m_b = lambda lp: lp.plants[0].plant.params.m_b  # noqa: E731
        loop = eqx.tree_at(m_b, loop, m_b(loop) * mass_scale)
    out = solve_chunk(loop, built.y0, jnp.asarray(0.0), jnp.asarray(T), ts, built.settings,
                      built.guards)  # fmt: skip
    return jnp.sum(out.record.e1**2) + jnp.sum(out.record.e2**2)


X0 = {"k1": 5.0, "mass_scale": 1.0}  # the scenario's own values: k1 = 5 for every follower


@pytest.fixture(scope="module")
def gradient(problem):
    """d cost / d k1 and d cost / d mass_scale at X0, from one reverse pass (one reverse-mode
    program to compile per solver, not one per parameter)."""
    built, ts, _ = problem
    assert (built.loop.controllers[0].controller.gains.k1 == X0["k1"]).all()
    both = jax.grad(lambda k1, m: _cost(built, ts, k1=k1, mass_scale=m), argnums=(0, 1))
    return dict(zip(X0, map(float, both(X0["k1"], X0["mass_scale"])), strict=True))


@pytest.mark.parametrize("which", ["k1", "mass_scale"])
def test_reverse_mode_gradient_matches_finite_differences(problem, gradient, which):
    built, ts, solver = problem
    x0, h = (5.0, 1e-4) if which == "k1" else (1.0, 1e-5)
    assert x0 == X0[which]
    cost = lambda x: _cost(built, ts, **{which: x})  # noqa: E731
    grad = gradient[which]
    fd = float((cost(x0 + h) - cost(x0 - h)) / (2 * h))
    assert abs(grad) > 1e-6  # the parameter matters, so the comparison means something
    assert grad == pytest.approx(fd, rel=1e-6 if solver == "rk4" else 1e-3)
