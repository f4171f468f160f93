"""Pieces shared by the baselines: the l-psi velocity law (eq. 4 inverted, the form of eq. 15),
the filtered velocity reference and computed torque on a model of eq. (3).

The l-psi model (4) is affine in the follower's velocity (v_j, omega_j):

    l'   = v_i cos psi - v_j cos phi + d omega_j sin phi
    psi' = omega_i - v_i sin psi / l + v_j sin phi / l + d omega_j cos phi / l

and its input matrix [[-cos phi, d sin phi], [sin phi / l, d cos phi / l]] has determinant
-d / l != 0 (d > 0: the sensor offset is what makes the l-psi outputs controllable, Desai et
al. 2001). Asking for l' = l_d' - zeta1' and psi' = psi_d' - zeta2' with the "virtual rates"
zeta1, zeta2 gives exactly the paper's eq. (15):

    v_ref     =  zeta1 cos phi - l zeta2 sin phi
    omega_ref = -zeta1 sin phi / d - l zeta2 cos phi / d

with zeta1 = k1 e1 - l_d' + v_i cos psi + extra1 and
     zeta2 = k2 e2 + omega_i - v_i sin psi / l - psi_d' + extra2,
so that (with exact leader data) e1' = -k1 e1 - extra1 and e2' = -k2 e2 - extra2.

The command is then saturated, |v_ref| <= v_max, |omega_ref| <= w_max: omega_ref carries a
factor l / d (= 10 for the paper's l_d = 3 m, d = 0.3 m), so an initial angle error of 0.8 rad
asks for 40 rad/s; a velocity loop that really tracks it diverges within 0.03 s (the secure
controller survives only because its k4 e4 torque loop is slow). Saturation is the standard
remedy of kinematic formation controllers; it is inactive once the formation is reached.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
from jax import Array

from ...formation._geometry import wrap_angle
from ...robots._dynamics import RobotParams, coriolis_matrix, damping_matrix, mass_matrix
from .._base import ControllerSignals, Measurement, nan2
from .._dsc import filter_step


class LpsiVelocity(NamedTuple):
    e1: Array  # eq. (7)
    e2: Array  # eq. (8), with the leader heading as given
    v_ref: Array  # (2,) the commanded (v, omega), eq. (15) form


def lpsi_velocity(
    m: Measurement,
    leader: Array,
    k1: Array,
    k2: Array,
    extra1: Array | float = 0.0,
    extra2: Array | float = 0.0,
    v_max: Array | float = jnp.inf,
    w_max: Array | float = jnp.inf,
) -> LpsiVelocity:
    """Desai et al.'s l-psi feedback linearisation; `leader` = (theta_i, v_i, omega_i) as
    the controller has it (received, possibly attacked (5), or the oracle's clean values)."""
    theta_i, v_i, w_i = leader[0], leader[1], leader[2]
    psi = m.phi + theta_i - m.theta  # below eq. (4)
    e1 = m.l - m.l_d  # (7)
    e2 = wrap_angle(psi - m.psi_d)  # (8)
    zeta1 = k1 * e1 - m.l_d_dot + v_i * jnp.cos(psi) + extra1
    zeta2 = k2 * e2 + w_i - v_i * jnp.sin(psi) / m.l - m.psi_d_dot + extra2
    s, c = jnp.sin(m.phi), jnp.cos(m.phi)
    v_ref = jnp.stack(
        [
            jnp.clip(zeta1 * c - m.l * zeta2 * s, -v_max, v_max),
            jnp.clip(-(zeta1 * s + m.l * zeta2 * c) / m.d, -w_max, w_max),
        ]
    )
    return LpsiVelocity(e1=e1, e2=e2, v_ref=v_ref)


class FilteredVelocityState(eqx.Module):
    """The filtered velocity reference v_f: T v_f' + v_f = v_ref (the DSC filter of eq. 11),
    which supplies the reference acceleration v_f' = (v_ref - v_f)/T for computed torque
    without differentiating received (possibly attacked) data."""

    v_f: Array  # (2,)


def filtered_velocity_update(
    state: FilteredVelocityState,
    state_dot: FilteredVelocityState,
    filter_time: Array,
    period: float | Array,
    exact_filters: bool,
) -> FilteredVelocityState:
    """One sampling period of the filter (sampled-data control): exact under the held
    reference, or forward Euler (FollowerController.sampled_update)."""
    if exact_filters:
        return FilteredVelocityState(v_f=filter_step(state.v_f, state_dot.v_f, filter_time, period))
    return FilteredVelocityState(v_f=state.v_f + period * state_dot.v_f)


class NominalModel(eqx.Module):
    """A model of eq. (3) the controller believes in (the paper's parameter set by default)."""

    params: RobotParams

    def torque(self, velocity: Array, accel: Array) -> Array:
        """Computed torque tau = M a + C(v) v + D v (eq. 3 without tau_d)."""
        p = self.params
        return (
            mass_matrix(p) @ accel
            + coriolis_matrix(p, velocity) @ velocity
            + damping_matrix(p) @ velocity
        )


def computed_torque(params: RobotParams, velocity: Array, accel: Array) -> Array:
    """tau = M a + C(v) v + D v for parameters `params` (eq. 3 without tau_d)."""
    return NominalModel(params).torque(velocity, accel)


def baseline_signals(e1, e2, v_ref, v_f, velocity) -> ControllerSignals:
    """Recorded signals of a baseline: alpha = v_ref, alpha_f = v_f, e4 = v - v_f; no theta_r,
    a_hat or RBFN (NaN)."""
    nan = jnp.full((), jnp.nan)
    return ControllerSignals(
        e1=e1,
        e2=e2,
        e3=nan,
        theta_r=nan,
        a_hat=nan2(),
        alpha=v_ref,
        alpha_f=v_f,
        e4=velocity - v_f,
        rbf_out=nan2(),
        W_norm=nan2(),
    )
