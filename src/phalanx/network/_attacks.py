"""Deception attacks, eq. (5): false data added to what a leader transmits to a follower.

A leader i transmits (theta_i, v_i, omega_i); the follower j receives
    vbar_i = v_i + a_v(t),  omegabar_i = omega_i + a_omega(t)   (eq. 5)
(and theta_i + a_theta(t), an extension: the paper leaves theta clean). An attack is a pure signal
on one link; it knows nothing of the controller it fools.
"""

from __future__ import annotations

import equinox as eqx
import numpy as np
from jax import Array

from .._signals import Signal, sum_into

FIELDS = ("theta", "v", "omega")
"""Order of the transmitted fields; attack arrays have this trailing axis."""


class LinkAttack(eqx.Module):
    """signal(t) added to `field` of the data received by follower slot `receiver`."""

    receiver: int = eqx.field(static=True)  # index into the engine's follower order
    field: int = eqx.field(static=True)  # index into FIELDS
    signal: Signal


class NetworkAttacks(eqx.Module):
    """All attacks of a scenario; links without an entry are clean."""

    entries: tuple[LinkAttack, ...]
    n_followers: int = eqx.field(static=True)

    def __call__(self, t: Array) -> Array:
        """(n_followers, 3) false data on each follower's incoming link, fields as FIELDS."""
        targets = [(e.receiver, e.field) for e in self.entries]
        shape = (self.n_followers, len(FIELDS))
        return sum_into(t, [e.signal for e in self.entries], targets, shape)

    def discontinuities(self) -> np.ndarray:
        parts = [e.signal.discontinuities() for e in self.entries]
        return np.unique(np.concatenate(parts)) if parts else np.zeros(0)


def received(transmitted: Array, attack: Array) -> Array:
    """Eq. (5): what the follower receives, (..., 3) as FIELDS."""
    return transmitted + attack
