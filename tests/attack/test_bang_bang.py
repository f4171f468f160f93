"""A case with a known answer: the synthesis' parameterisation and optimiser recover the
bang-bang optimum of a linear system with a bounded input and a quadratic objective.

For the scalar integrator x' = a(t), x(0) = 0, |a| <= 1 on [0, T], the objective
J = (x(T/2) - (x(T) - x(T/2)))^2 = (int_0^{T/2} a - int_{T/2}^T a)^2 is a convex function of a,
so its maximum over the box lies at a vertex: a = s on the first half and -s on the second
(s = +-1), J* = T^2. The integrator is solved by diffrax (Tsit5, told the window's edges), the
attack is the spline basis squashed by the bound, the ascent is attack/_synthesize.ascend.
"""

from __future__ import annotations

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

from phalanx.attack._basis import SplineBasis
from phalanx.attack._budget import parse_budget
from phalanx.attack._reach import Channel, Reach
from phalanx.attack._synthesize import OptimiserOptions, _State, ascend

jax.config.update("jax_enable_x64", True)
T = 4.0


def test_recovers_the_bang_bang_optimum_of_a_scalar_integrator():
    reach = Reach((Channel(0, None, "v"),), 0.0, T)
    budget = parse_budget("v=1.0")
    basis = SplineBasis(0.25)

    def objective(z):
        (signal,) = basis.signals(z, reach, budget)
        term = diffrax.ODETerm(lambda t, x, args: signal(t))
        sol = diffrax.diffeqsolve(
            term, diffrax.Tsit5(), 0.0, T - 1e-12, 0.01, jnp.asarray(0.0),
            saveat=diffrax.SaveAt(ts=jnp.array([T / 2, T - 1e-12])),
            stepsize_controller=diffrax.PIDController(rtol=1e-10, atol=1e-12),
        )  # fmt: skip
        half, end = sol.ys
        return (half - (end - half)) ** 2

    value_and_grad = jax.jit(jax.value_and_grad(objective))

    def step(z):
        v, g = value_and_grad(z)
        return float(v), float(v), g, None

    options = OptimiserOptions(iterations=150, restarts=2, learning_rate=0.5, init_scale=0.3)
    state = _State((1, basis.n_params(reach)), options,
                   lambda rng: basis.initial(rng, reach, options.init_scale))  # fmt: skip
    ascend(step, state, options)
    best = int(np.argmax(state.best_value))
    assert state.best_value[best] >= 0.98 * T**2  # J* = T^2 = 16
    (signal,) = basis.signals(jnp.asarray(state.best_z[best]), reach, budget)
    t = np.linspace(0.0, T, 801)[:-1]
    a = np.asarray(jax.vmap(signal)(jnp.asarray(t)))
    s = np.sign(a[0])
    away = np.abs(t - T / 2) > 0.5  # away from the switch and the ends
    away &= (t > 0.3) & (t < T - 0.3)
    first, second = away & (t < T / 2), away & (t > T / 2)
    assert np.all(s * a[first] > 0.95) and np.all(-s * a[second] > 0.95)
    # the history is recorded for each restart and rises
    assert np.all(np.isfinite(state.value))
    assert state.value[best, -1] > state.value[best, 0]
