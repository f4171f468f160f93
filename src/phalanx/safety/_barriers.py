"""Control barrier functions of a unicycle on the torque level, at a point ahead of its axle.

A unicycle's centre c cannot move sideways, so a barrier on c has no control authority along
the axle. The point p = c + a (cos theta, sin theta) a distance a > 0 ahead can move in any
direction (Robotarium's uni_barrier_cert uses the same point), and with the body's dynamics
(eq. 3) its acceleration is affine in the wheel torques:

    p'  = R(theta) S v,                 S = diag(1, a),  v = (v, omega)
    p'' = R(theta) S v' + omega R(theta) (-a omega, v),   v' = A tau + b   (eq. 3, tau_d = 0)

A barrier h(p) = |p - o|^2 - D^2 of a disc of radius D about o has relative degree two in tau,
so the filter keeps the high-order condition (Xiao and Belta 2019)

    h'' + (k1 + k2) h' + k1 k2 h >= 0,

which makes {h >= 0} forward invariant when h' + k1 h >= 0 at the start and the model is
exact. It is one linear row g . tau >= b per barrier. The radii are grown by the look-ahead
(|c_i - c_j| >= |p_i - p_j| - a_i - a_j), so a barrier that holds keeps the bodies apart.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from ..robots._dynamics import RobotParams, velocity_derivative


class PointAhead(NamedTuple):
    """One robot's point ahead: its position, velocity, and its acceleration as P tau + q."""

    p: Array  # (2,)
    p_dot: Array  # (2,)
    P: Array  # (2, 2)
    q: Array  # (2,)

    def acceleration(self, tau: Array) -> Array:
        return self.P @ tau + self.q


def _rotation(theta: Array) -> Array:
    c, s = jnp.cos(theta), jnp.sin(theta)
    return jnp.array([[c, -s], [s, c]])


def kinematics(pose: Array, velocity: Array, a: Array, accel: Array) -> tuple[Array, Array, Array]:
    """(p, p', p'') of the point `a` ahead of a body at `pose` with `velocity` (v, omega) and
    velocity derivative `accel` (v', omega')."""
    rot = _rotation(pose[2])
    v, omega = velocity[0], velocity[1]
    p = pose[:2] + a * rot[:, 0]
    p_dot = rot @ jnp.stack([v, a * omega])
    p_ddot = rot @ jnp.stack([accel[0], a * accel[1]]) + omega * (rot @ jnp.stack([-a * omega, v]))
    return p, p_dot, p_ddot


def point_ahead(params: RobotParams, pose: Array, velocity: Array, a: Array) -> PointAhead:
    """The point ahead of a torque-driven body, its acceleration affine in the torques (eq. 3
    without the disturbance, which the filter does not know)."""
    zero = jnp.zeros(2)
    b = velocity_derivative(params, velocity, zero, zero)
    columns = [velocity_derivative(params, velocity, e, zero) - b for e in jnp.eye(2)]
    A = jnp.stack(columns, axis=-1)
    p, p_dot, q = kinematics(pose, velocity, a, b)
    rot = _rotation(pose[2])
    P = rot @ jnp.diag(jnp.stack([jnp.ones_like(a), a])) @ A
    return PointAhead(p, p_dot, P, q)


class Row(NamedTuple):
    """Barrier rows g . tau >= b of one robot (leaves with a leading row axis) and their h."""

    g: Array  # (K, 2)
    b: Array  # (K,)
    h: Array  # (K,) the barrier's value now [m^2]


def keep_out(me: PointAhead, other: Array, other_dot: Array, other_ddot: Array, radius: Array,
             share: Array, k1, k2) -> Row:  # fmt: skip
    """Rows keeping `me.p` outside discs of `radius` about points `other` (M, 2) moving with
    `other_dot`, `other_ddot`; `share` (M,) of the condition this robot takes (1/2 when the
    other filters too and takes the other half; its acceleration is then not needed)."""
    dp = me.p - other
    dv = me.p_dot - other_dot
    h = jnp.sum(dp * dp, -1) - radius**2
    h_dot = 2.0 * jnp.sum(dp * dv, -1)
    rest = 2.0 * jnp.sum(dv * dv, -1) + (k1 + k2) * h_dot + k1 * k2 * h
    other_term = jnp.where(share < 1.0, 0.0, 2.0 * jnp.sum(dp * other_ddot, -1))
    g = 2.0 * dp @ me.P
    b = -share * rest + other_term - 2.0 * dp @ me.q
    return Row(g, b, h)


def keep_off_segments(me: PointAhead, nearest: Array, tangent: Array, inside: Array,
                      shift_dot: Array, shift_ddot: Array, radius: Array, k1,
                      k2) -> Row:  # fmt: skip
    """Rows keeping `me.p` a distance `radius` from segments (M) whose nearest points are
    `nearest` (M, 2), moving rigidly with `shift_dot`, `shift_ddot`: the nearest point slides
    along a segment (only the normal part of the relative velocity changes the gap) or sits at
    an end."""
    dp = me.p - nearest
    dv = me.p_dot - shift_dot
    along = jnp.sum(dv * tangent, -1, keepdims=True) * tangent
    dv_gap = jnp.where(inside[:, None], dv - along, dv)
    h = jnp.sum(dp * dp, -1) - radius**2
    h_dot = 2.0 * jnp.sum(dp * dv, -1)
    rest = 2.0 * jnp.sum(dv_gap * dv, -1) + (k1 + k2) * h_dot + k1 * k2 * h
    g = 2.0 * dp @ me.P
    b = -rest + 2.0 * jnp.sum(dp * shift_ddot, -1) - 2.0 * dp @ me.q
    return Row(g, b, h)


def stay_within(me: PointAhead, centre: Array, centre_dot: Array, centre_ddot: Array,
                reach: Array, k1, k2) -> Row:  # fmt: skip
    """One row keeping a point `centre` (2,) within `reach` of `me.p` (the leader inside the
    follower's sensing range): h = reach^2 - |p - centre|^2."""
    dp = me.p - centre
    dv = me.p_dot - centre_dot
    h = reach**2 - jnp.sum(dp * dp)
    h_dot = -2.0 * jnp.sum(dp * dv)
    rest = -2.0 * jnp.sum(dv * dv) + 2.0 * jnp.sum(dp * centre_ddot) + (k1 + k2) * h_dot
    rest = rest + k1 * k2 * h
    g = -2.0 * dp @ me.P
    b = -rest + 2.0 * dp @ me.q
    return Row(g[None], b[None], h[None])
