"""The DSC first-order filter Gamma alpha_f' + alpha_f = alpha (below eq. 11).

For a step of alpha from alpha_f(0) = a0 to a constant a1 at t = 0 the exact response is
alpha_f(t) = a1 + (a0 - a1) exp(-t/Gamma), per channel (Gamma diagonal, given as a 2-vector).
"""

from __future__ import annotations

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from phalanx.control._dsc import filter_rate

TS = np.linspace(0.0, 2.0, 41)  # 5 time constants of the slower channel below


@jax.jit
def step_response(alpha_f0, alpha, gamma):
    term = diffrax.ODETerm(lambda t, af, args: filter_rate(af, args[0], args[1]))
    sol = diffrax.diffeqsolve(
        term,
        diffrax.Tsit5(),
        t0=0.0,
        t1=TS[-1],
        dt0=1e-3,
        y0=alpha_f0,
        args=(alpha, gamma),
        saveat=diffrax.SaveAt(ts=jnp.asarray(TS)),
        # local error control at 1e-12 keeps the global error of this stable linear ODE
        # ~1e-11, three orders below the 1e-8 asked of the response
        stepsize_controller=diffrax.PIDController(rtol=1e-12, atol=1e-12),
        max_steps=100_000,
    )
    return sol.ys


@pytest.mark.parametrize("gamma", [(0.05, 0.4), (0.4, 0.05)])  # swapped: channels must not mix
def test_unit_step_response_is_exponential(gamma):
    ys = np.asarray(step_response(jnp.zeros(2), jnp.ones(2), jnp.asarray(gamma)))
    expected = 1.0 - np.exp(-TS[:, None] / np.asarray(gamma)[None, :])
    np.testing.assert_allclose(ys, expected, rtol=0, atol=1e-8)
    # one time constant: 1 - 1/e of the step (a wrong Gamma, e.g. Gamma^-1, fails by O(1))
    for k, g in enumerate(gamma):
        i = int(np.argmin(abs(TS - g)))
        assert TS[i] == pytest.approx(g)  # 0.05 = TS[1], 0.4 = TS[8]
        assert ys[i, k] == pytest.approx(1 - np.exp(-1.0), abs=1e-8)


def test_step_between_nonzero_levels():
    a0, a1, gamma = np.array([0.7, -1.5]), np.array([-2.0, 3.0]), np.array([0.1, 0.25])
    ys = np.asarray(step_response(jnp.asarray(a0), jnp.asarray(a1), jnp.asarray(gamma)))
    expected = a1 + (a0 - a1) * np.exp(-TS[:, None] / gamma)
    np.testing.assert_allclose(ys, expected, rtol=0, atol=1e-8)


def test_filter_rate_formula():
    rate = filter_rate(jnp.array([1.0, -2.0]), jnp.array([3.0, 2.0]), jnp.array([0.5, 4.0]))
    np.testing.assert_allclose(np.asarray(rate), [4.0, 1.0], rtol=1e-15)
