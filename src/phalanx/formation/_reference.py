"""Desired formation: l_d(t) and psi_d(t) per leader-follower edge, with exact time derivatives.

The derivatives l_d', psi_d' that the controller needs (eq. 15) come from forward-mode automatic
differentiation of the reference signals, not from finite differences.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .._signals import Signal


class ReferenceChange(eqx.Module):
    """signal(t) added to l_d (quantity 0) or psi_d (quantity 1) of follower slot `follower`."""

    follower: int = eqx.field(static=True)
    quantity: int = eqx.field(static=True)
    signal: Signal


class FormationReference(eqx.Module):
    """l_d, psi_d of every follower: constants plus optional time-varying changes."""

    l_d: Array  # (F,)
    psi_d: Array  # (F,)
    changes: tuple[ReferenceChange, ...] = ()

    def _value(self, t: Array) -> Array:
        ref = jnp.stack([self.l_d, self.psi_d], axis=-1) + 0.0 * t
        for c in self.changes:
            ref = ref.at[c.follower, c.quantity].add(c.signal(t))
        return ref

    def __call__(self, t: Array) -> tuple[Array, Array]:
        """(value, time derivative), each (F, 2) with columns (l_d, psi_d)."""
        if not self.changes:
            value = self._value(t)
            return value, jnp.zeros_like(value)
        return jax.jvp(self._value, (t,), (jnp.ones_like(t),))

    def discontinuities(self) -> np.ndarray:
        parts = [c.signal.discontinuities() for c in self.changes]
        return np.unique(np.concatenate(parts)) if parts else np.zeros(0)
