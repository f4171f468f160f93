"""What a follower's sensors return at a control sample: the truth, plus Gaussian noise, then
quantised; its own (v, omega) from wheel encoders when it has them.

    y_meas = q * round((y + n) / q),   n ~ N(0, sigma^2),  for y in (l, phi, theta, v, omega)

(q = 0: not quantised). An encoder of N counts per revolution reports floor(wheel angle /
(2 pi / N)); the wheel speed at a sample is the count difference since the follower's previous
sample times 2 pi / N over the control period (the estimator of a real motor controller, with
its quantisation of 2 pi / (N h)), and

    v = r (w_R + w_L) / 2,   omega = r (w_R - w_L) / (2 R)

with the robot's wheel radius r and half track R. The noise is drawn from a key derived from the
scenario's seed and the sample's index, so a run is replayable bit for bit.

Gradients (attack synthesis) pass a quantiser and a counter straight through: the rounding's
derivative is taken as 1, not 0. With the noise added before the quantiser the expected
reading is a smooth function of the truth with slope ~1, and a derivative of 0 would cut the
follower's own motion out of the loop's gradient (as if its sensors did not see it move). The
values are those of round and floor, bit for bit.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from ..control._base import Measurement

CHANNELS = ("l", "phi", "theta", "v", "omega")
"""The measured quantities, in the order of the arrays' trailing axis."""


@jax.custom_jvp
def straight_round(x: Array) -> Array:
    """jnp.round, differentiated as the identity (straight through)."""
    return jnp.round(x)


@jax.custom_jvp
def straight_floor(x: Array) -> Array:
    """jnp.floor, differentiated as the identity (straight through)."""
    return jnp.floor(x)


@straight_round.defjvp
def _round_jvp(primals, tangents):
    return straight_round(primals[0]), tangents[0]


@straight_floor.defjvp
def _floor_jvp(primals, tangents):
    return straight_floor(primals[0]), tangents[0]


def quantise(x: Array, quantum: Array) -> Array:
    """x rounded to the nearest multiple of `quantum` (unchanged where quantum = 0)."""
    safe = jnp.where(quantum > 0.0, quantum, 1.0)
    return jnp.where(quantum > 0.0, straight_round(x / safe) * safe, x)


class Encoders(eqx.Module):
    """Wheel encoders of every follower (leaves (F,))."""

    counts: Array  # counts per wheel revolution (0: this follower has no encoders)
    wheel_radius: Array  # r [m]
    half_track: Array  # R [m]

    @property
    def resolution(self) -> Array:
        """(F,) the wheel angle of one count [rad]."""
        return 2.0 * jnp.pi / jnp.where(self.counts > 0, self.counts, 1)

    def wheel_speeds(self, velocity: Array) -> Array:
        """(F, 2) right and left wheel speeds [rad/s] of body velocities (F, 2)."""
        v, w = velocity[:, 0], velocity[:, 1]
        r, R = self.wheel_radius, self.half_track
        return jnp.stack([(v + R * w) / r, (v - R * w) / r], -1)

    def count(self, angles: Array) -> Array:
        """(F, 2) the counters' readings of the wheel angles."""
        return straight_floor(angles / self.resolution[:, None])

    def body_velocity(self, counts: Array, previous: Array, period: float | Array) -> Array:
        """(F, 2) (v, omega) estimated from two readings one control period apart."""
        speeds = (counts - previous) * self.resolution[:, None] / period
        r, R = self.wheel_radius, self.half_track
        return jnp.stack(
            [r * (speeds[:, 0] + speeds[:, 1]) / 2.0, r * (speeds[:, 0] - speeds[:, 1]) / (2 * R)],
            -1,
        )


class Sensors(eqx.Module):
    """Every follower's sensor model (leaves (F, 5) over CHANNELS, or (F,))."""

    noise: Array  # (F, 5) standard deviations, in the channel's unit
    quantum: Array  # (F, 5) quantisation steps (0: none)
    encoders: Encoders | None = None  # None: v and omega are measured directly

    def measure(self, m: Measurement, key: Array, encoder_velocity: Array | None,
                row: tuple[int, int] | None = None) -> Measurement:  # fmt: skip
        """The follower's measurement as its sensors return it (shapes (F, ...)). With `row` =
        (slot, n): these sensors and `m` are one follower's (leaves (1, ...)) of a fleet of n,
        and its noise is row `slot` of the fleet's draw (a robot in a process of its own, the
        fleet, is measured as it is in the whole fleet's run)."""
        velocity = m.velocity
        if encoder_velocity is not None and self.encoders is not None:
            has = (self.encoders.counts > 0)[:, None]
            velocity = jnp.where(has, encoder_velocity, m.velocity)
        true = jnp.stack([m.l, m.phi, m.theta, velocity[:, 0], velocity[:, 1]], -1)
        if row is None:
            draw = jax.random.normal(key, true.shape, true.dtype)
        else:
            slot, n = row
            draw = jax.random.normal(key, (n, true.shape[1]), true.dtype)[slot : slot + 1]
        noisy = true + self.noise * draw
        out = quantise(noisy, self.quantum)
        return m._replace(l=out[:, 0], phi=out[:, 1], theta=out[:, 2], velocity=out[:, 3:5])
