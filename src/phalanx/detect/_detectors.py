"""Detectors: a statistic of the normalised residual g_k (detect/_residual.py) per follower and
sample, and an alarm when it exceeds a threshold.

- chi-squared: s_k = g_k (memoryless; Mo and Sinopoli's chi^2 detector).
- windowed chi-squared: s_k = g_k + ... + g_{k-N+1}, the last N samples (N static).
- CUSUM: s_k = max(0, s_{k-1} + g_k - b) with drift b, reset to 0 after an alarm (Page's
  test on g_k, as Murguia and Ruths use it on a residual's normalised square).

A detector is an `equinox.Module` of one follower (a user's own subclasses `Detector` and is
registered with `phalanx.register_detector`): `init()` its state before the first sample,
`update(state, g)` -> (state, statistic), and `after_alarm(state)` the state once it alarmed.
The same functions run inside the sampled loop's control step and, over a recorded stream of
g, in `phalanx calibrate` and `phalanx detect` (`replay`): one definition, so the calibrated
threshold is the threshold of the loop.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array


class Detector(eqx.Module):
    """The base of every detector (shapes are one follower's)."""

    threshold: Array  # () alarm when the statistic exceeds it (inf: never)

    def init(self):
        """The state before the first sample (a pytree of arrays)."""
        return ()

    def update(self, state, g: Array) -> tuple[object, Array]:
        """(the state after sample g, the statistic there)."""
        raise NotImplementedError

    def after_alarm(self, state):
        """The state once the detector has alarmed (default: unchanged)."""
        return state

    def step(self, state, g: Array) -> tuple[object, Array, Array]:
        """One sample: (state, statistic, alarm)."""
        state, statistic = self.update(state, g)
        alarm = statistic > self.threshold
        reset = self.after_alarm(state)
        state = jax.tree.map(lambda a, b: jnp.where(alarm, a, b), reset, state)
        return state, statistic, alarm


class ChiSquared(Detector):
    def update(self, state, g):
        return state, g


class WindowedChiSquared(Detector):
    window: int = eqx.field(static=True, default=10)

    def init(self):
        return (jnp.zeros(self.window), jnp.zeros((), jnp.int32))

    def update(self, state, g):
        buffer, at = state
        buffer = buffer.at[at].set(g)
        return (buffer, (at + 1) % self.window), jnp.sum(buffer)


class Cusum(Detector):
    drift: Array  # b: the increment g - b is negative on average without attack

    def init(self):
        return jnp.zeros(())

    def update(self, state, g):
        s = jnp.maximum(0.0, state + g - self.drift)
        return s, s

    def after_alarm(self, state):
        return jnp.zeros_like(state)


def replay(detector: Detector, g: Array, started: Array | None = None):
    """The detector over a recorded stream g (..., K) of one follower's samples: (statistic,
    alarm), each (..., K). `started` (..., K) bool: samples before the first are skipped as
    the loop skips them (default: all started)."""

    def one(stream, begun):
        def body(state, x):
            g_k, b_k = x
            new, stat, alarm = detector.step(state, g_k)
            new = jax.tree.map(lambda a, b: jnp.where(b_k, a, b), new, state)
            return new, (jnp.where(b_k, stat, 0.0), alarm & b_k)

        _, out = jax.lax.scan(body, detector.init(), (stream, begun))
        return out

    g = jnp.asarray(g)
    begun = jnp.ones(g.shape, bool) if started is None else jnp.asarray(started)
    flat_g, flat_b = g.reshape(-1, g.shape[-1]), begun.reshape(-1, g.shape[-1])
    stat, alarm = jax.vmap(one)(flat_g, flat_b)
    return stat.reshape(g.shape), alarm.reshape(g.shape)
