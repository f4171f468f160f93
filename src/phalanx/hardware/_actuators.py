"""Motors: a torque limit per wheel and an optional first-order lag.

    tau_applied = sat(tau_cmd)                       (no lag)
    T_m tau_m' = sat(tau_cmd) - tau_m,  tau_applied = tau_m   (lag T_m > 0)

sat clips each wheel to [-tau_max, tau_max]. The lag is the motor's electrical (current-loop)
time constant; its state is integrated with the plant, in the continuous and the sampled loop
alike. An infinite limit and no lag leave the commanded torque as it is, bit for bit.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jax import Array


class Actuators(eqx.Module):
    """Every follower's motors; leaves have a leading follower axis (F,)."""

    torque_limit: Array  # (F,) [N m] per wheel; inf: no limit
    lag: Array | None = None  # (F,) [s] motor time constants (a follower without: NaN); None:
    # no follower has a lag (and there is no motor state)

    def saturate(self, tau: Array) -> Array:
        """(F, 2) commanded torques clipped to the limit of each follower's wheels."""
        limit = self.torque_limit[:, None]
        return jnp.clip(tau, -limit, limit)

    def initial_state(self, n_followers: int) -> Array | None:
        """The lagged torques at t = 0: zero (the motors start at rest)."""
        return None if self.lag is None else jnp.zeros((n_followers, 2))

    def applied(self, tau_cmd: Array, motors: Array | None) -> Array:
        """The torque that reaches the wheels."""
        if motors is None or self.lag is None:
            return self.saturate(tau_cmd)
        return jnp.where(jnp.isnan(self.lag)[:, None], self.saturate(tau_cmd), motors)

    def motor_rates(self, tau_cmd: Array, motors: Array | None) -> Array | None:
        """d tau_m / dt of the lagged motors (None without a lag; 0 for a follower without)."""
        if motors is None or self.lag is None:
            return None
        lagged = ~jnp.isnan(self.lag)[:, None]
        lag = jnp.where(lagged, self.lag[:, None], 1.0)
        return jnp.where(lagged, (self.saturate(tau_cmd) - motors) / lag, 0.0)
