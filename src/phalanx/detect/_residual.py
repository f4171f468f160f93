"""A follower's residual: what its own sensors say its leader did, against what the network
says the leader did (docs/detection.md has the derivation).

The leader's position relative to the follower's sensor, in world axes, is measured at every
sample by the range-bearing sensor and the heading sensor (eq. 1):

    z_k = l_k (cos b_k, sin b_k),   b_k = theta_j,k - phi_k

and it moves by the leader's displacement minus the sensor's (eq. 2, differentiated as eq. 4):

    z_k = z_{k-1} + u_k + w_k,
    u_k = h/2 (V_k-1 + V_k)                                                 received, trapezoid
          - v_j h c(theta_a + omega_j h / 2) - d_j (c(theta_j,k) - c(theta_a))     own motion
    V_k = v_i c(theta_i)                             the last message the follower holds

with c(a) = (cos a, sin a), theta_a = theta_j,k - omega_j h, and (v_j, omega_j) the follower's
own velocity over the period (its encoders' mean, or the mean of its two measurements). The
held message is taken as current, as the controller takes it: a stale one (a replay, a long
delay) then shows as an inconsistency once the leader turns, and a short gap (loss, jitter, a
lower message rate) costs the small error of a zero-order hold. A Kalman filter on z with the
received data as its input gives the innovation

    nu_k = z_k - (z_hat_{k-1} + u_k),   S_k = P_k|k-1 + R_k

zero-mean and white with covariance S_k when the data is genuine (R_k: the sensor noise and
quantisation mapped through z = l c(b)). False data in v_i or theta_i enters u_k and biases
nu_k. The received heading and turn rate are checked against each other as well, at each new
message (stamps s' < s of the previous and this one):

    r_theta,k = wrap(theta_i - theta_i') - (s - s')/2 (omega_i' + omega_i)

(zero up to the trapezoid's error for a genuine leader, variance `heading_noise`^2; 0 at a
sample without a new message). The
residual is r_k = (nu_k, r_theta,k) and its normalised square, the statistic every detector
reads, is g_k = nu_k' S_k^-1 nu_k + (r_theta,k / heading_noise)^2. Under the model's
assumptions its first term is chi-squared with 2 degrees of freedom; the second is ~0 for an
honest leader, whose messages are exact, and grows with false data in omega or theta alone.
`phalanx calibrate` measures what g really is on a scenario (its mean is in the file).
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
from jax import Array

DIM = 3  # (nu_x, nu_y, r_theta)


def _wrap(angle: Array) -> Array:
    return jnp.pi - jnp.mod(jnp.pi - angle, 2.0 * jnp.pi)


def _c(angle: Array) -> Array:
    return jnp.stack([jnp.cos(angle), jnp.sin(angle)], -1)


class ResidualModel(eqx.Module):
    """One follower's residual filter (leaves of one follower; vmap over followers)."""

    noise: Array  # (5,) sensor standard deviations (hardware/_sensors.CHANNELS)
    quantum: Array  # (5,) quantisation steps
    encoders: Array  # () bool: (v, omega) are the encoders' means over the period
    process_noise: Array  # () [m / sqrt(s)] what the kinematic model leaves out
    heading_noise: Array  # () [rad] the received heading's consistency tolerance
    floor: Array  # () [m] a floor on the position noise (exact sensors: S stays invertible)


class ResidualState(NamedTuple):
    """What the filter carries from one of the follower's samples to its next."""

    z_hat: Array  # (2,) estimate of the leader's position from the sensor, world axes [m]
    P: Array  # (2, 2) its covariance
    measured: Array  # (5,) the previous sample's measurement
    received: Array  # (3,) the previous sample's received (theta, v, omega)
    stamp: Array  # () [s] when the data in `received` was the leader's
    velocity: Array  # (2,) the leader's velocity V_k-1 the previous sample used [m/s]
    started: Array  # () bool: a sample has been seen


class ResidualOutput(NamedTuple):
    residual: Array  # (3,) (nu_x [m], nu_y [m], r_theta [rad]); zero at the first sample
    nis: Array  # () the normalised squared residual g_k


def initial_residual_state() -> ResidualState:
    return ResidualState(jnp.zeros(2), jnp.eye(2), jnp.zeros(5), jnp.zeros(3), jnp.zeros(()),
                         jnp.zeros(2), jnp.array(False))  # fmt: skip


def measurement_position(measured: Array) -> Array:
    """z = l c(theta - phi): the leader seen from the sensor, world axes."""
    return measured[0] * _c(measured[2] - measured[1])


def measurement_covariance(model: ResidualModel, measured: Array) -> Array:
    """R_k: the variances of l and of the bearing b = theta - phi (noise plus a uniform
    quantisation error q^2 / 12), through the Jacobian of z = l c(b)."""
    var = model.noise**2 + model.quantum**2 / 12.0
    var_l = var[0] + model.floor**2
    var_b = var[1] + var[2]
    l, b = measured[0], measured[2] - measured[1]
    J = jnp.array([[jnp.cos(b), -l * jnp.sin(b)], [jnp.sin(b), l * jnp.cos(b)]])
    return J @ jnp.diag(jnp.stack([var_l, var_b])) @ J.T


def own_displacement(model: ResidualModel, measured: Array, previous: Array, d: Array,
                     h: Array) -> Array:  # fmt: skip
    """The sensor's displacement over the period from the follower's own (v, omega): the
    encoders' means, or the mean of the two samples' measurements."""
    v = jnp.where(model.encoders, measured[3], 0.5 * (measured[3] + previous[3]))
    w = jnp.where(model.encoders, measured[4], 0.5 * (measured[4] + previous[4]))
    theta = measured[2]
    theta_a = theta - w * h
    return v * h * _c(theta_a + 0.5 * w * h) + d * (_c(theta) - _c(theta_a))


def leader_velocity(received: Array) -> Array:
    """V: the leader's velocity by the message (theta, v, omega) the follower holds."""
    return received[1] * _c(received[0])


def heading_consistency(received: Array, stamp: Array, state: ResidualState) -> Array:
    """r_theta: a new message's heading change against its turn rates (0 without one)."""
    new = stamp != state.stamp
    dt = stamp - state.stamp
    r = _wrap(received[0] - state.received[0]) - 0.5 * dt * (received[2] + state.received[2])
    return jnp.where(new, r, 0.0)


def residual_step(model: ResidualModel, state: ResidualState, measured: Array, received: Array,
                  stamp: Array, d: Array, h: Array,
                  ) -> tuple[ResidualState, ResidualOutput]:  # fmt: skip
    """One sample of the follower's filter (period h): (its state at the sample, the residual).
    `stamp`: when the data in `received` was the leader's."""
    z = measurement_position(measured)
    R = measurement_covariance(model, measured)
    velocity = leader_velocity(received)
    u = 0.5 * h * (state.velocity + velocity) - own_displacement(
        model, measured, state.measured, d, h
    )
    z_prior = state.z_hat + u
    P_prior = state.P + model.process_noise**2 * h * jnp.eye(2)
    nu = z - z_prior
    S = P_prior + R
    K = jnp.linalg.solve(S, P_prior).T  # P S^-1 (S and P symmetric)
    z_hat = z_prior + K @ nu
    eye = jnp.eye(2)
    P = (eye - K) @ P_prior @ (eye - K).T + K @ R @ K.T  # Joseph form: stays symmetric
    r_theta = heading_consistency(received, stamp, state)
    nis = nu @ jnp.linalg.solve(S, nu) + (r_theta / model.heading_noise) ** 2
    started = state.started
    new = ResidualState(
        z_hat=jnp.where(started, z_hat, z),
        P=jnp.where(started, P, R + model.floor**2 * eye),
        measured=measured,
        received=received,
        stamp=stamp,
        velocity=velocity,
        started=jnp.array(True),
    )
    residual = jnp.where(started, jnp.concatenate([nu, r_theta[None]]), 0.0)
    return new, ResidualOutput(residual, jnp.where(started, nis, 0.0))
