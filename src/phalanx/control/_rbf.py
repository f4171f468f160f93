"""Gaussian radial basis functions (Section 2.2).

    phi_l(X) = exp(-(X - xi_l)^T (X - xi_l) / eta)

On a lattice of centres xi in L^D (L the levels of one axis) the Gaussian factorises over the
axes, phi_{a1..aD}(X) = prod_k exp(-(X_k - L[a_k])^2 / eta), so the basis vector is an outer
product of short vectors. We split the axes into two halves, evaluate each half's Gaussians on
its own sub-lattice (|L|^(D/2) exponentials each) and take one outer product: for the paper's
lattice {-1, 0, 1}^6 that is 2 x 27 exponentials instead of 729. (A chain of D-1 outer products
needs only D |L| = 18, but XLA fuses the whole chain into each consumer and re-derives every index
through D-1 reshapes there, which made the weight update (24) three times slower.)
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
        return _lattice(self.levels, self.dim)

    def __call__(self, x: Array) -> Array:
        """Phi(X), shape (K^dim,), for one input X of shape (dim,)."""
        half = self.dim // 2
        if half == 0:  # one axis: nothing to split
            return _gaussians(x, _lattice(self.levels, self.dim), self.width)
        first = _gaussians(x[:half], _lattice(self.levels, half), self.width)
        second = _gaussians(x[half:], _lattice(self.levels, self.dim - half), self.width)
        return (first[:, None] * second[None, :]).reshape(-1)  # C order: first half slowest


def _lattice(levels: Array, dim: int) -> Array:
    """(K^dim, dim) centres of the lattice levels^dim, the first axis varying slowest."""
    grids = jnp.meshgrid(*([levels] * dim), indexing="ij")
    return jnp.stack([g.reshape(-1) for g in grids], axis=-1)


def _gaussians(x: Array, centres: Array, width: Array) -> Array:
    """exp(-|x - xi|^2 / eta) for each row xi of `centres`."""
    return jnp.exp(-jnp.sum((x[None, :] - centres) ** 2, axis=-1) / width)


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
        return _gaussians(x, self.centres_, self.width)
