"""Unicycle kinematics, eq. (2): q' = [cos th, 0; sin th, 0; 0, 1] [v, omega]."""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array


def unicycle_rates(pose: Array, velocity: Array) -> Array:
    """Eq. (2). `pose` (..., 3) = (x, y, theta); `velocity` (..., 2) = (v, omega) -> q' (..., 3)."""
    theta = pose[..., 2]
    v, omega = velocity[..., 0], velocity[..., 1]
    return jnp.stack([v * jnp.cos(theta), v * jnp.sin(theta), omega], axis=-1)
