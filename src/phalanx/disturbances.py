"""External torque disturbances tau_d on the followers' wheels (eq. 3)."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax import Array

from .signals import Signal

WHEELS = ("right", "left")


class WheelDisturbance(eqx.Module):
    """signal(t) [N m] on wheel `wheel` (0 right, 1 left) of follower slot `follower`."""

    follower: int = eqx.field(static=True)
    wheel: int = eqx.field(static=True)
    signal: Signal


class Disturbances(eqx.Module):
    """All disturbances of a scenario; tau_d(t) is (n_followers, 2)."""

    entries: tuple[WheelDisturbance, ...]
    n_followers: int = eqx.field(static=True)

    def __call__(self, t: Array) -> Array:
        tau_d = jnp.zeros((self.n_followers, 2)) + 0.0 * t
        for e in self.entries:
            tau_d = tau_d.at[e.follower, e.wheel].add(e.signal(t))
        return tau_d

    def discontinuities(self) -> np.ndarray:
        parts = [e.signal.discontinuities() for e in self.entries]
        return np.unique(np.concatenate(parts)) if parts else np.zeros(0)
