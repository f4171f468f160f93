"""The root leader: a kinematic unicycle (eq. 2) driven by prescribed velocity commands."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax import Array

from ..signals import SignalSum


class VelocityProfile(eqx.Module):
    """Prescribed (v(t), omega(t)) of the root leader."""

    v: SignalSum
    omega: SignalSum

    def __call__(self, t: Array) -> Array:
        return jnp.stack([self.v(t), self.omega(t)])

    def discontinuities(self) -> np.ndarray:
        return np.union1d(self.v.discontinuities(), self.omega.discontinuities())
