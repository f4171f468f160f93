"""Unicycle kinematics, eq. (2), integrated with diffrax: circles and straight lines.

With constant (v, omega != 0) the robot drives a circle of radius |v/omega| about
c = p0 + (v/omega) (-sin th0, cos th0) (to the left of the heading for v/omega > 0), with
th(t) = th0 + omega t and p(t) = c + (v/omega) (sin th(t), -cos th(t)); after one period
2 pi/|omega| it is back at p0. With omega = 0 it drives the straight line p0 + v t (cos, sin).
"""

from __future__ import annotations

import math

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from phalanx.robots._kinematics import unicycle_rates

FRACTIONS = np.linspace(0.0, 1.0, 17)  # save points as fractions of the horizon (last is 1.0)

# Tsit5 with rtol = atol = 1e-12 over one period keeps the global error ~1e-11 (a few hundred
# steps, each with local error <~1e-12 relative to |q| <~ 25); 1e-8 is the tolerance used below:
# three orders of head-room, yet a wrong sign or a cos/sin swap in eq. (2) is an O(1) error.
TOL = 1e-8


@jax.jit
def integrate(pose0, velocity, t1):
    """Poses at t1 * FRACTIONS for constant (v, omega), eq. (2)."""
    term = diffrax.ODETerm(lambda t, y, args: unicycle_rates(y, args))
    sol = diffrax.diffeqsolve(
        term,
        diffrax.Tsit5(),
        t0=0.0,
        t1=t1,
        dt0=t1 / 200,
        y0=pose0,
        args=velocity,
        saveat=diffrax.SaveAt(ts=t1 * jnp.asarray(FRACTIONS)),
        stepsize_controller=diffrax.PIDController(rtol=1e-12, atol=1e-12),
        max_steps=100_000,
    )
    return sol.ys


coord = st.floats(-10.0, 10.0)
heading = st.floats(-math.pi, math.pi)
speeds = st.floats(0.2, 2.0) | st.floats(-2.0, -0.2)
turn_rates = st.floats(0.3, 2.0) | st.floats(-2.0, -0.3)


@settings(max_examples=25, deadline=None)
@given(coord, coord, heading, speeds, turn_rates)
def test_constant_turn_is_a_circle(x0, y0, th0, v, w):
    period = 2 * math.pi / abs(w)
    ys = np.asarray(integrate(jnp.array([x0, y0, th0]), jnp.array([v, w]), period))
    rho = v / w
    centre = np.array([x0 - rho * math.sin(th0), y0 + rho * math.cos(th0)])
    ts = period * FRACTIONS
    th = th0 + w * ts
    # heading grows linearly
    np.testing.assert_allclose(ys[:, 2], th, atol=TOL)
    # every sample is on the circle of radius |v/omega| about the predicted centre ...
    radii = np.hypot(ys[:, 0] - centre[0], ys[:, 1] - centre[1])
    np.testing.assert_allclose(radii, abs(rho), atol=TOL)
    # ... at the predicted place on it
    expected = np.stack([centre[0] + rho * np.sin(th), centre[1] - rho * np.cos(th)], -1)
    np.testing.assert_allclose(ys[:, :2], expected, atol=TOL)
    # half a period: diametrically opposite the start
    half = len(FRACTIONS) // 2
    np.testing.assert_allclose(ys[half, :2], 2 * centre - np.array([x0, y0]), atol=TOL)
    # one full period: back at the start, heading turned by exactly one revolution
    np.testing.assert_allclose(ys[-1, :2], [x0, y0], atol=TOL)
    np.testing.assert_allclose(ys[-1, 2], th0 + math.copysign(2 * math.pi, w), atol=TOL)


@settings(max_examples=15, deadline=None)
@given(coord, coord, heading, speeds, st.floats(0.5, 5.0))
def test_zero_turn_rate_is_a_straight_line(x0, y0, th0, v, t1):
    ys = np.asarray(integrate(jnp.array([x0, y0, th0]), jnp.array([v, 0.0]), t1))
    ts = t1 * FRACTIONS
    np.testing.assert_allclose(ys[:, 0], x0 + v * ts * math.cos(th0), atol=TOL)
    np.testing.assert_allclose(ys[:, 1], y0 + v * ts * math.sin(th0), atol=TOL)
    np.testing.assert_allclose(ys[:, 2], th0, atol=TOL)


def test_unicycle_rates_batched():
    poses = jnp.array([[0.0, 0.0, 0.0], [1.0, 2.0, math.pi / 2], [0.0, 0.0, math.pi]])
    vels = jnp.array([[2.0, 0.5], [3.0, -1.0], [1.0, 0.0]])
    expected = [[2.0, 0.0, 0.5], [0.0, 3.0, -1.0], [-1.0, 0.0, 0.0]]
    np.testing.assert_allclose(np.asarray(unicycle_rates(poses, vels)), expected, atol=1e-15)
