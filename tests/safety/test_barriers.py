"""Each barrier row g . tau >= b is the high-order condition h'' + (k1 + k2) h' + k1 k2 h >= 0
itself: g . tau - b equals that expression, with h' and h'' taken by automatic
differentiation of h along the body's own dynamics (eq. 3)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from phalanx.robots._dynamics import paper_robot_params, velocity_derivative
from phalanx.safety._barriers import keep_off_segments, keep_out, point_ahead, stay_within
from phalanx.safety._obstacles import nearest_on_segments

K1, K2, A = 1.7, 2.9, 0.3
PARAMS = paper_robot_params()


def _state(seed):
    rng = np.random.default_rng(seed)
    pose = jnp.asarray([rng.normal(), rng.normal(), rng.uniform(-3, 3)])
    velocity = jnp.asarray([rng.normal(), rng.normal()])
    tau = jnp.asarray(rng.normal(size=2) * 20)
    return pose, velocity, tau


def _point(pose, velocity):
    rot = jnp.array([[jnp.cos(pose[2]), -jnp.sin(pose[2])], [jnp.sin(pose[2]), jnp.cos(pose[2])]])
    return pose[:2] + A * rot[:, 0]


def _condition(h_of_point, pose, velocity, tau):
    """h'' + (k1 + k2) h' + k1 k2 h along eq. (2)-(3) under the torque tau."""

    def rates(z):
        pose, velocity = z
        th = pose[2]
        return (jnp.stack([velocity[0] * jnp.cos(th), velocity[0] * jnp.sin(th), velocity[1]]),
                velocity_derivative(PARAMS, velocity, tau, jnp.zeros(2)))  # fmt: skip

    def h(z):
        return h_of_point(_point(*z))

    def h_dot(z):
        return jax.jvp(h, (z,), (rates(z),))[1]

    z = (pose, velocity)
    h0, h1 = h(z), h_dot(z)
    h2 = jax.jvp(h_dot, (z,), (rates(z),))[1]
    return h2 + (K1 + K2) * h1 + K1 * K2 * h0


@pytest.mark.parametrize("seed", range(5))
def test_keep_out_of_a_disc(seed):
    pose, velocity, tau = _state(seed)
    o, radius = jnp.array([2.0, -1.0]), 0.8
    me = point_ahead(PARAMS, pose, velocity, jnp.asarray(A))
    row = keep_out(me, o[None], jnp.zeros((1, 2)), jnp.zeros((1, 2)), jnp.asarray([radius]),
                   jnp.ones(1), K1, K2)  # fmt: skip
    expected = _condition(lambda p: jnp.sum((p - o) ** 2) - radius**2, pose, velocity, tau)
    assert np.isclose(float(row.g[0] @ tau - row.b[0]), float(expected), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_keep_off_a_segment(seed):
    pose, velocity, tau = _state(seed)
    seg = jnp.array([[-3.0, 2.0, 4.0, 1.0]]) if seed % 2 else jnp.array([[1.0, 1.0, 1.5, 4.0]])
    me = point_ahead(PARAMS, pose, velocity, jnp.asarray(A))
    q, tangent, inside = nearest_on_segments(me.p, seg)
    row = keep_off_segments(me, q, tangent, inside, jnp.zeros((1, 2)), jnp.zeros((1, 2)),
                            jnp.asarray([0.5]), K1, K2)  # fmt: skip

    def h(p):
        near, _, _ = nearest_on_segments(p, seg)
        return jnp.sum((p - near[0]) ** 2) - 0.25

    expected = _condition(h, pose, velocity, tau)
    assert np.isclose(float(row.g[0] @ tau - row.b[0]), float(expected), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_stay_within_reach_of_a_point(seed):
    pose, velocity, tau = _state(seed)
    c = jnp.array([1.0, 0.5])
    me = point_ahead(PARAMS, pose, velocity, jnp.asarray(A))
    row = stay_within(me, c, jnp.zeros(2), jnp.zeros(2), jnp.asarray(4.0), K1, K2)
    expected = _condition(lambda p: 16.0 - jnp.sum((p - c) ** 2), pose, velocity, tau)
    assert np.isclose(float(row.g[0] @ tau - row.b[0]), float(expected), rtol=1e-9, atol=1e-9)
