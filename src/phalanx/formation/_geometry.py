"""Relative distance and bearing between a leader i and the front sensor of a follower j.

Eq. (1): the sensor sits a distance d_j ahead of the follower's axle centre;

    l_ij   = |p_i - s_j|,   s_j = p_j + d_j (cos th_j, sin th_j)
    phi_ij = th_j - atan2(y_i - y_sj, x_i - x_sj)          (quadrant-correct atan2)
    psi_ij = phi_ij + th_i - th_j                           (below eq. 4)

Eq. (4) is the time derivative of (1) along the unicycle kinematics (2).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array


def wrap_angle(angle: Array) -> Array:
    """Wrap to (-pi, pi]."""
    return jnp.pi - jnp.mod(jnp.pi - angle, 2.0 * jnp.pi)


class PairGeometry(NamedTuple):
    """Eq. (1) for one (or a batch of) leader-follower pairs. phi and psi are wrapped."""

    l: Array
    phi: Array
    psi: Array


def pair_geometry(leader_pose: Array, follower_pose: Array, d: Array) -> PairGeometry:
    """Eq. (1). Poses (..., 3) = (x, y, theta); d (...) sensor offset of the follower."""
    th_j = follower_pose[..., 2]
    dx = leader_pose[..., 0] - follower_pose[..., 0] - d * jnp.cos(th_j)
    dy = leader_pose[..., 1] - follower_pose[..., 1] - d * jnp.sin(th_j)
    l = jnp.hypot(dx, dy)
    bearing = jnp.arctan2(dy, dx)
    phi = wrap_angle(th_j - bearing)
    psi = wrap_angle(leader_pose[..., 2] - bearing)
    return PairGeometry(l=l, phi=phi, psi=psi)


def lpsi_rates(
    geom: PairGeometry, leader_velocity: Array, follower_velocity: Array, d: Array
) -> tuple[Array, Array]:
    """Eq. (4): (l', psi') from the pair geometry and both robots' (v, omega)."""
    v_i, w_i = leader_velocity[..., 0], leader_velocity[..., 1]
    v_j, w_j = follower_velocity[..., 0], follower_velocity[..., 1]
    l, phi, psi = geom
    l_dot = v_i * jnp.cos(psi) - v_j * jnp.cos(phi) + d * w_j * jnp.sin(phi)
    psi_dot = w_i - v_i * jnp.sin(psi) / l + v_j * jnp.sin(phi) / l + d * w_j * jnp.cos(phi) / l
    return l_dot, psi_dot
