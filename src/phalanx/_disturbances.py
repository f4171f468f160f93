"""External torque disturbances tau_d on the followers' wheels (eq. 3)."""

from __future__ import annotations

import equinox as eqx
import numpy as np
from jax import Array

from ._signals import Signal, sum_into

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
        targets = [(e.follower, e.wheel) for e in self.entries]
        return sum_into(t, [e.signal for e in self.entries], targets, (self.n_followers, 2))

    def discontinuities(self) -> np.ndarray:
        parts = [e.signal.discontinuities() for e in self.entries]
        return np.unique(np.concatenate(parts)) if parts else np.zeros(0)
