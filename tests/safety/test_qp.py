"""The filter's planar QP against OSQP (a reference solver) on random instances, and its
derivative against finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import osqp
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from phalanx.safety import solve_planar_qp


def _osqp(u_nom, g, b):
    """min |u - u_nom|^2 s.t. g u >= b with OSQP; None where it finds the problem infeasible."""
    solver = osqp.OSQP()
    solver.setup(P=sp.csc_matrix(2 * np.eye(2)), q=-2 * u_nom, A=sp.csc_matrix(g), l=b,
                 u=np.full(len(b), np.inf), eps_abs=1e-10, eps_rel=1e-10, max_iter=200_000,
                 polishing=True, verbose=False)  # fmt: skip
    out = solver.solve(raise_error=False)
    if out.info.status_val not in (1, 2):  # solved, solved inaccurate
        return None
    return np.asarray(out.x)


_solve = jax.jit(solve_planar_qp)


def _instance(seed, k):
    rng = np.random.default_rng(seed)
    u_nom = rng.normal(size=2) * 10
    g = rng.normal(size=(k, 2))
    # feasible by construction: every row holds at a random point with a random slack
    point = rng.normal(size=2) * 5
    b = g @ point - rng.exponential(2.0, size=k)
    return u_nom, g, b


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 8))
def test_matches_osqp_on_random_feasible_instances(seed, k):
    u_nom, g, b = _instance(seed, k)
    pad = 8 - k  # one compiled program: rows beyond k are inactive
    active = jnp.arange(8) < k
    sol = _solve(jnp.asarray(u_nom), jnp.asarray(np.pad(g, ((0, pad), (0, 0)))),
                 jnp.asarray(np.pad(b, (0, pad))), active)  # fmt: skip
    ref = _osqp(u_nom, g, b)
    assert ref is not None
    assert not bool(sol.infeasible)
    u = np.asarray(sol.u)
    assert np.all(g @ u - b >= -1e-8 * (1 + np.abs(b)))
    # the same minimiser: OSQP to its 1e-10 tolerances, polished
    assert np.allclose(u, ref, atol=1e-6 * (1 + np.abs(ref).max()))
    cost, ref_cost = np.sum((u - u_nom) ** 2), np.sum((ref - u_nom) ** 2)
    assert cost <= ref_cost + 1e-6 * (1 + ref_cost)


def test_inactive_rows_and_a_feasible_nominal_leave_the_command_alone():
    u_nom, g, b = _instance(3, 5)
    active = jnp.array([True, False, True, False, False])
    b = np.where(np.asarray(active), g @ u_nom - 1.0, 1e9)  # active rows hold at u_nom
    sol = solve_planar_qp(jnp.asarray(u_nom), jnp.asarray(g), jnp.asarray(b), active)
    assert np.array_equal(np.asarray(sol.u), u_nom)  # bit for bit: the nominal is candidate 0
    assert int(sol.active) == 0


def test_an_empty_feasible_set_is_flagged():
    g = jnp.array([[1.0, 0.0], [-1.0, 0.0]])
    b = jnp.array([1.0, 1.0])  # u_x >= 1 and u_x <= -1
    sol = solve_planar_qp(jnp.zeros(2), g, b, jnp.ones(2, bool))
    assert bool(sol.infeasible)
    assert np.all(np.isfinite(np.asarray(sol.u)))


def test_one_active_row_is_the_projection_and_two_the_vertex():
    g = jnp.array([[1.0, 0.0], [0.0, 1.0]])
    sol = solve_planar_qp(jnp.array([-1.0, 5.0]), g, jnp.array([2.0, 0.0]), jnp.ones(2, bool))
    assert np.allclose(sol.u, [2.0, 5.0]) and int(sol.active) == 1
    sol = solve_planar_qp(jnp.array([-1.0, -5.0]), g, jnp.array([2.0, 3.0]), jnp.ones(2, bool))
    assert np.allclose(sol.u, [2.0, 3.0]) and int(sol.active) == 2


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_derivative_matches_finite_differences(seed):
    u_nom, g, b = _instance(seed, 4)
    b = b + 8.0  # push the nominal out, so that some rows are active

    def f(u):
        return jnp.sum(solve_planar_qp(u, jnp.asarray(g), jnp.asarray(b), jnp.ones(4, bool)).u ** 2)

    grad = np.asarray(jax.grad(f)(jnp.asarray(u_nom)))
    eps = 1e-6
    fd = np.array([(f(jnp.asarray(u_nom + eps * e)) - f(jnp.asarray(u_nom - eps * e))) / (2 * eps)
                   for e in np.eye(2)])  # fmt: skip
    assert np.all(np.isfinite(grad))
    assert np.allclose(grad, fd, rtol=1e-5, atol=1e-6)
