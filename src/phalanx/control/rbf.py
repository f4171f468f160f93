"""Gaussian radial basis functions (Section 2.2).

    phi_l(X) = exp(-(X - xi_l)^T (X - xi_l) / eta)

On a lattice of centres xi in L^D (L the levels of one axis) the Gaussian factorises over the
axes, phi_{a1..aD}(X) = prod_k exp(-(X_k - L[a_k])^2 / eta), so the basis vector is an outer
product of D short vectors: D * |L| exponentials instead of |L|^D. For the paper's lattice
{-1, 0, 1}^6 that is 18 instead of 729.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jax import Array


class LatticeBasis(eqx.Module):
    """Centres on the lattice levels^dim (C order: the first input axis varies slowest)."""

    levels: Array  # (K,)
    width: Array  # eta
    dim: int = eqx.field(static=True)

    @property
    def size(self) -> int:
        return int(self.levels.shape[-1]) ** self.dim

    def centres(self) -> Array:
        """(K^dim, dim) explicit centres, in the order of `__call__`'s output."""
        grids = jnp.meshgrid(*([self.levels] * self.dim), indexing="ij")
        return jnp.stack([g.reshape(-1) for g in grids], axis=-1)

    def __call__(self, x: Array) -> Array:
        """Phi(X), shape (K^dim,), for one input X of shape (dim,)."""
        factors = jnp.exp(-((x[:, None] - self.levels[None, :]) ** 2) / self.width)
        phi = factors[0]
        for k in range(1, self.dim):
            phi = (phi[:, None] * factors[k][None, :]).reshape(-1)
        return phi


class CentreBasis(eqx.Module):
    """Explicitly listed centres, evaluated directly."""

    centres_: Array  # (N_h, dim)
    width: Array

    @property
    def size(self) -> int:
        return int(self.centres_.shape[0])

    def centres(self) -> Array:
        return self.centres_

    def __call__(self, x: Array) -> Array:
        return jnp.exp(-jnp.sum((x[None, :] - self.centres_) ** 2, axis=-1) / self.width)
