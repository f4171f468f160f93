"""Sensors, encoders and motors (hardware/): the models are exact where they should be, and
their noise and quantisation are what they say."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from phalanx.control._base import Measurement
from phalanx.hardware._actuators import Actuators
from phalanx.hardware._sensors import Encoders, Sensors, quantise

finite = st.floats(-1e3, 1e3, allow_nan=False)
step = st.floats(1e-4, 1.0)


@settings(max_examples=200, deadline=None)
@given(finite, step)
def test_quantisation_rounds_to_the_nearest_step(x: float, q: float):
    y = float(quantise(jnp.asarray(x), jnp.asarray(q)))
    assert abs(y - x) <= q / 2 * (1 + 1e-9) + 1e-12
    assert abs(y / q - round(y / q)) < 1e-6
    assert float(quantise(jnp.asarray(x), jnp.asarray(0.0))) == x


def _measurement(n: int) -> Measurement:
    z = jnp.zeros(n)
    return Measurement(l=z + 3.0, phi=z + 0.1, theta=z - 0.2, velocity=jnp.ones((n, 2)),
                       d=z + 0.3, l_d=z + 3.0, psi_d=z, l_d_dot=z, psi_d_dot=z)  # fmt: skip


def test_zero_noise_and_no_quantisation_return_the_truth_exactly():
    m = _measurement(4)
    zero = Sensors(noise=jnp.zeros((4, 5)), quantum=jnp.zeros((4, 5)))
    out = zero.measure(m, jax.random.PRNGKey(1), None)
    for name in ("l", "phi", "theta", "velocity"):
        np.testing.assert_array_equal(getattr(out, name), getattr(m, name))


def test_noise_has_the_configured_standard_deviation():
    n = 20_000
    sigma = jnp.asarray([0.01, 0.002, 0.005, 0.03, 0.04])
    sensors = Sensors(noise=jnp.broadcast_to(sigma, (n, 5)), quantum=jnp.zeros((n, 5)))
    m = _measurement(n)
    out = sensors.measure(m, jax.random.PRNGKey(2), None)
    errors = np.stack([out.l - m.l, out.phi - m.phi, out.theta - m.theta,
                       out.velocity[:, 0] - 1.0, out.velocity[:, 1] - 1.0], -1)  # fmt: skip
    # the sample std's relative standard error is 1 / sqrt(2 n) = 0.5 %: within 3 %
    np.testing.assert_allclose(errors.std(axis=0), sigma, rtol=0.03)
    again = sensors.measure(m, jax.random.PRNGKey(2), None)
    np.testing.assert_array_equal(again.l, out.l)


def test_encoders_estimate_a_constant_speed_to_one_count_per_period():
    enc = Encoders(counts=jnp.asarray([4096]), wheel_radius=jnp.asarray([0.15]),
                   half_track=jnp.asarray([0.75]))  # fmt: skip
    velocity = jnp.asarray([[0.8, 0.3]])
    speeds = enc.wheel_speeds(velocity)
    h = 0.01
    angles = np.arange(50)[:, None, None] * h * np.asarray(speeds)[None]
    counts = np.stack([np.asarray(enc.count(jnp.asarray(a))) for a in angles])
    estimates = [enc.body_velocity(jnp.asarray(counts[k]), jnp.asarray(counts[k - 1]), h)
                 for k in range(1, 50)]  # fmt: skip
    one_count = 2 * np.pi / 4096 / h  # [rad/s] of wheel speed
    v_bound = 0.15 * one_count  # both wheels off by at most one count each
    for est in estimates:
        assert abs(float(est[0, 0]) - 0.8) <= v_bound + 1e-12
        assert abs(float(est[0, 1]) - 0.3) <= v_bound / 0.75 + 1e-12
    mean = np.mean([np.asarray(e)[0] for e in estimates], axis=0)
    np.testing.assert_allclose(mean, [0.8, 0.3], atol=v_bound / 10)  # the errors average out


def test_motors_saturate_and_lag():
    act = Actuators(torque_limit=jnp.asarray([5.0, jnp.inf]), lag=jnp.asarray([0.02, jnp.nan]))
    cmd = jnp.asarray([[10.0, -3.0], [100.0, -100.0]])
    np.testing.assert_array_equal(act.saturate(cmd), [[5.0, -3.0], [100.0, -100.0]])
    motors = jnp.zeros((2, 2))
    # the lagged follower relaxes towards the saturated command, the other gets it at once
    np.testing.assert_array_equal(act.applied(cmd, motors)[1], [100.0, -100.0])
    np.testing.assert_allclose(act.motor_rates(cmd, motors)[0], [5.0 / 0.02, -3.0 / 0.02])
    np.testing.assert_array_equal(act.motor_rates(cmd, motors)[1], [0.0, 0.0])
    t, x, dt = 0.0, jnp.zeros((2, 2)), 1e-5
    while t < 0.02 - 1e-12:  # exact first-order response: 1 - 1/e of the step after T
        x = x + dt * act.motor_rates(cmd, x)
        t += dt
    np.testing.assert_allclose(x[0], np.array([5.0, -3.0]) * (1 - np.exp(-1)), rtol=1e-3)


def test_quantisers_are_rounded_exactly_and_differentiated_straight_through():
    import jax
    import jax.numpy as jnp

    from phalanx.hardware._sensors import quantise, straight_floor

    with jax.enable_x64(True):
        x = jnp.linspace(-3.0, 3.0, 101)
        q = jnp.full(101, 0.25)
        assert (quantise(x, q) == jnp.round(x / 0.25) * 0.25).all()  # the values: round's
        assert (straight_floor(x) == jnp.floor(x)).all()
        # the derivative: 1 (0 would cut the follower's own motion out of the loop's gradient)
        assert (jax.vmap(jax.grad(lambda s: quantise(s, jnp.asarray(0.25))))(x) == 1.0).all()
        assert (jax.vmap(jax.grad(straight_floor))(x) == 1.0).all()
        assert jax.grad(lambda s: quantise(s, jnp.asarray(0.0)))(0.3) == 1.0  # unquantised
