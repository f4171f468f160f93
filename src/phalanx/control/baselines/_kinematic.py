"""Kinematic l-psi formation control (Desai, Ostrowski & Kumar, IEEE T-RA 17(6), 2001) with a
computed-torque velocity loop on the nominal model.

Outer loop (kinematic, eq. 4 inverted; see `common.lpsi_velocity`): from the RECEIVED leader
data (theta_i, vbar_i, omegabar_i) of eq. (5), so an attack on the link fools it,

    zeta1 = k1 e1 - l_d' + vbar cos psi,   zeta2 = k2 e2 + omegabar - vbar sin psi / l - psi_d'
    v_ref = (zeta1 cos phi - l zeta2 sin phi,  -(zeta1 sin phi + l zeta2 cos phi) / d)

saturated to |v_ref| <= v_max, |omega_ref| <= w_max (see `common`), which is eq. (15) without
the attack-compensation tanh terms: with clean data e1' = -k1 e1, e2' = -k2 e2; an attack a
enters as e1' = -k1 e1 - a_v cos psi, e2' = -k2 e2 - a_w + a_v sin psi / l (eq. 12), i.e. a bounded
error of order |a| / k that the controller cannot see.

Inner loop (dynamic, eq. 3): filtered reference T v_f' + v_f = v_ref, v_f(0) = v_ref(0), and
computed torque on the NOMINAL model (no disturbance knowledge)

    tau = M_n (v_f' + k_v (v_f - v)) + C_n(v) v + D_n v,

which, when the nominal model is exact and tau_d = 0, gives (v - v_f)' = -k_v (v - v_f).
"""

from __future__ import annotations

import equinox as eqx
from jax import Array

from .._base import FollowerController, Measurement
from .._dsc import filter_rate
from ._common import (
    FilteredVelocityState,
    NominalModel,
    baseline_signals,
    filtered_velocity_update,
    lpsi_velocity,
)


class KinematicGains(eqx.Module):
    k1: Array  # [1/s] distance-error rate
    k2: Array  # [1/s] angle-error rate
    k_v: Array  # [1/s] velocity-loop rate
    filter_time: Array  # (2,) [s] reference filter T
    v_max: Array  # [m/s] saturation of the commanded v
    w_max: Array  # [rad/s] saturation of the commanded omega


class KinematicController(FollowerController):
    """Desai et al.'s l-psi law on received data + nominal computed torque."""

    gains: KinematicGains
    nominal: NominalModel

    def velocity_command(self, state: FilteredVelocityState) -> Array:
        """v_f, the filtered velocity reference the computed-torque loop tracks."""
        return state.v_f

    def initial_state(self, m: Measurement, received: Array) -> FilteredVelocityState:
        g = self.gains
        return FilteredVelocityState(
            v_f=lpsi_velocity(m, received, g.k1, g.k2, v_max=g.v_max, w_max=g.w_max).v_ref
        )

    def sampled_update(self, state, state_dot, period, exact_filters):
        return filtered_velocity_update(
            state, state_dot, self.gains.filter_time, period, exact_filters
        )

    def __call__(self, state: FilteredVelocityState, m: Measurement, received: Array):
        g = self.gains
        e1, e2, v_ref = lpsi_velocity(m, received, g.k1, g.k2, v_max=g.v_max, w_max=g.w_max)
        v_f_dot = filter_rate(state.v_f, v_ref, g.filter_time)
        accel = v_f_dot + g.k_v * (state.v_f - m.velocity)
        tau = self.nominal.torque(m.velocity, accel)
        signals = baseline_signals(e1, e2, v_ref, state.v_f, m.velocity)
        return tau, FilteredVelocityState(v_f=v_f_dot), signals
