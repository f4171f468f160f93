"""The stepping floor: what diffrax's own machinery costs per step for a state of a given size.

The engine's solve is `diffeqsolve` on one flat state vector (phalanx.sim.simulate.solve_chunk).
Here the same solver, step-size controller, tolerances and error norm integrate a state of the
same size whose vector field costs next to nothing (y' = -a y + sin(20 t), elementwise), so the
time per step is close to what no vector field, however fast, can remove: the Runge-Kutta stage
combinations, the error estimate and norm, and the accept/reject logic, each a pass over the
whole state. It is an empirical floor, the cheapest step we found (the vector fields y' = -y +
sin(20 t) and y' = sin(20 t) make steps 15 % and 2x dearer); multiplied by a run's step count it
estimates the least that run can cost under diffrax on this machine.
"""

from __future__ import annotations

import time

import diffrax
import jax
import jax.numpy as jnp

from phalanx.sim._simulate import _rms_norm
from phalanx.sim._solvers import ADAPTIVE_SOLVERS


def step_floor(n_states: int, settings, horizon: float = 2.0, repeats: int = 3) -> float:
    """Best-of-`repeats` wall seconds per attempted (accepted or rejected) step (~200 steps).

    Meant for states that fit in cache, like one paper-sine run (5,875 states): above ~10^5
    states a step is bound by memory traffic and the measured floor depends on what else the
    process has allocated (in one process after a 376 k-state run it came out above that run's
    own cost per step), so it is not used for the scaling benchmark."""
    rates = jnp.linspace(1.0, 50.0, n_states)

    @jax.jit
    def solve(y0):
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(lambda t, y, args: -rates * y + jnp.sin(20.0 * t)),
            ADAPTIVE_SOLVERS[settings.method](),
            t0=0.0,
            t1=horizon,
            dt0=settings.dt,
            y0=y0,
            saveat=diffrax.SaveAt(t1=True),
            stepsize_controller=diffrax.PIDController(
                rtol=settings.rtol, atol=settings.atol, norm=_rms_norm
            ),
            max_steps=settings.max_steps,
            throw=False,
        )
        return sol.stats["num_accepted_steps"] + sol.stats["num_rejected_steps"], sol.ys

    y0 = jnp.ones(n_states)
    steps = int(jax.block_until_ready(solve(y0))[0])  # compiles
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(solve(y0))
        best = min(best, time.perf_counter() - t)
    return best / steps
