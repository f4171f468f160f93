"""Torque-level dynamics of a differential-drive robot, eq. (3).

    M v' + C(v) v + D v + tau_d = tau,      v = (v, omega),  tau = (tau_right, tau_left)

The rows of M, C and D are the right and the left wheel. The paper prints

    C(v) = r m_b c / (2 R) [[1, -R], [-1, -R]],

which has units kg m (times a velocity: kg m^2/s), not a torque (kg m^2/s^2). The constrained
Lagrangian of a robot whose centre of mass is a distance c ahead of the wheel axle gives

    m v' - m_b c omega^2 = (tau_r + tau_l)/r,   I omega' + m_b c v omega = R (tau_r - tau_l)/r,

whose right/left split is C(v) = r m_b c omega / (2R) [[1, -R], [-1, -R]]: the printed matrix
times omega. `tests/robots/test_lagrangian.py` checks this against an independent numerical
computation of the constrained Lagrangian. See docs/equations.md.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jax import Array


class RobotParams(eqx.Module):
    """Physical parameters of one robot (SI units); leaves may carry a leading robot axis."""

    R: Array  # half of the track width [m]
    r: Array  # wheel radius [m]
    c: Array  # distance from the wheel-axle centre to the centre of mass [m]
    m_b: Array  # body mass [kg]
    m_w: Array  # mass of one wheel with its motor [kg]
    J_c: Array  # body inertia about the vertical axis through its centre of mass [kg m^2]
    J_w: Array  # inertia of one wheel with its motor about the wheel axle [kg m^2]
    J_m: Array  # diametral inertia of the wheels with motors (enters J once, as printed) [kg m^2]
    d1: Array  # viscous damping of the right wheel [N m s]
    d2: Array  # viscous damping of the left wheel [N m s]

    @property
    def m1(self) -> Array:
        """m1 = r (m_b + 2 m_w)/2 + J_w/r (eq. 3)."""
        return self.r * (self.m_b + 2.0 * self.m_w) / 2.0 + self.J_w / self.r

    @property
    def J(self) -> Array:
        """J = m_b c^2 + 2 m_w R^2 + J_c + J_m (eq. 3)."""
        return self.m_b * self.c**2 + 2.0 * self.m_w * self.R**2 + self.J_c + self.J_m

    @property
    def m2(self) -> Array:
        """m2 = r J/(2R) + R J_w/r (eq. 3)."""
        return self.r * self.J / (2.0 * self.R) + self.R * self.J_w / self.r


PAPER_ROBOT = dict(
    R=0.75, r=0.15, c=0.3, m_b=30.0, m_w=1.0, J_c=15.625, J_w=0.005, J_m=0.0025, d1=5.0, d2=5.0
)
"""The parameter set of the paper's reference [30] (Fukao et al.), used for every robot."""


def paper_robot_params() -> RobotParams:
    """The paper's robot (Section 4), as float64 scalars."""
    return RobotParams(**{k: jnp.asarray(v, dtype=jnp.float64) for k, v in PAPER_ROBOT.items()})


def _rows(a: Array, b: Array, c: Array, d: Array) -> Array:
    """[[a, b], [c, d]] for scalars or equal-shaped arrays (trailing (2, 2))."""
    return jnp.stack([jnp.stack([a, b], -1), jnp.stack([c, d], -1)], -2)


def mass_matrix(p: RobotParams) -> Array:
    """M = [[m1, m2], [m1, -m2]] (eq. 3)."""
    return _rows(p.m1, p.m2, p.m1, -p.m2)


def coriolis_matrix(p: RobotParams, velocity: Array) -> Array:
    """C(v) = r m_b c omega/(2R) [[1, -R], [-1, -R]] (eq. 3 with the missing omega restored)."""
    omega = velocity[..., 1]
    g = p.r * p.m_b * p.c * omega / (2.0 * p.R)
    one = jnp.ones_like(g)
    return g[..., None, None] * _rows(one, -p.R * one, -one, -p.R * one)


def damping_matrix(p: RobotParams) -> Array:
    """D = (1/r) [[d1, R d1], [d2, -R d2]] (eq. 3): viscous friction on each wheel's spin."""
    return _rows(p.d1, p.R * p.d1, p.d2, -p.R * p.d2) / p.r[..., None, None]


def input_matrix_B() -> Array:
    """B = 1/2 [[1, 1], [1, -1]] (eq. 20); B M = diag(m1, m2)."""
    return 0.5 * jnp.array([[1.0, 1.0], [1.0, -1.0]])


def velocity_derivative(p: RobotParams, velocity: Array, tau: Array, tau_d: Array) -> Array:
    """v' from eq. (3): M v' = tau - C(v) v - D v - tau_d.

    B M = diag(m1, m2), so instead of a 2x2 solve we apply B and divide (exact, cheaper,
    and batch-friendly). Shapes (..., 2).
    """
    rhs = (
        tau - _matvec(coriolis_matrix(p, velocity), velocity) - _matvec(damping_matrix(p), velocity)
    )
    rhs = rhs - tau_d
    b_rhs = 0.5 * jnp.stack([rhs[..., 0] + rhs[..., 1], rhs[..., 0] - rhs[..., 1]], -1)
    return jnp.stack([b_rhs[..., 0] / p.m1, b_rhs[..., 1] / p.m2], -1)


def _matvec(a: Array, x: Array) -> Array:
    # Multiply-and-sum rather than einsum: a 2x2 product as a dot is one library call per
    # evaluation on XLA's CPU backend, as a reduction it fuses with its neighbours.
    return jnp.sum(a * x[..., None, :], axis=-1)
