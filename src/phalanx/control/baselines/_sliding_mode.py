"""Robust sliding-mode formation control with boundary layers, in the spirit of Defoort,
Floquet, Kokosy & Perruquetti (IEEE T-IE 55(11), 2008; the paper's reference [24]): no
adaptation and no learning, fixed robust gains sized from KNOWN bounds on the attack and the
disturbance, the discontinuous sign replaced by sat(s / phi) to avoid chattering.

Level 1 (kinematic), sliding variables s1 = e1, s2 = e2 (eqs. 7, 8). With received data
vbar = v + a_v, omegabar = omega + a_w (eq. 5), the error dynamics (12) under the l-psi law
(`common.lpsi_velocity`, the form of eq. 15) are e1' = -k1 e1 - extra1 - a_v cos psi,
e2' = -k2 e2 - extra2 - a_w + a_v sin psi / l. The robust terms

    extra1 = rho_v sat(e1 / phi_e),   extra2 = (rho_v / l + rho_w) sat(e2 / phi_e)

dominate the attack when rho_v >= |a_v|, rho_w >= |a_w|, so outside the boundary layer
|e| > phi_e the errors reach it in finite time (e e' <= -k e^2 - (rho - |a|)|e|): the same
structure as the paper's zeta (15) with a_hat tanh(a_hat e / eps) replaced by a fixed
rho sat(e / phi).

Level 2 (dynamic), s = v - v_f with T v_f' + v_f = v_ref. In the B coordinates of eq. (20)
(B M = diag(m1, m2)): m s' = B(tau - C v - D v - tau_d) - m v_f'; the control

    B tau = diag(m1n, m2n)(v_f' - lam s) + B (C_n v + D_n v) - rho_tau sat(s / phi_s)
    tau   = M_n (v_f' - lam s) + C_n v + D_n v - B^{-1} rho_tau sat(s / phi_s)

makes s reach |s| <= phi_s when rho_tau bounds |B tau_d| plus the nominal-model error.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jax import Array

from ...formation._geometry import wrap_angle
from .._base import FollowerController, Measurement
from .._dsc import filter_rate
from ._common import (
    FilteredVelocityState,
    NominalModel,
    baseline_signals,
    filtered_velocity_update,
    lpsi_velocity,
)


def sat(x: Array) -> Array:
    """The boundary-layer saturation: x for |x| <= 1, sign(x) beyond."""
    return jnp.clip(x, -1.0, 1.0)


class SlidingModeGains(eqx.Module):
    k1: Array  # [1/s]
    k2: Array  # [1/s]
    rho_v: Array  # [m/s] bound on |a_v| covered
    rho_w: Array  # [rad/s] bound on |a_w| covered
    phi_e: Array  # boundary layer of s1, s2 [m, rad]
    lam: Array  # [1/s] velocity sliding-surface rate
    rho_tau: Array  # (2,) [N m] bound on |B tau_d| + model error, (translational, rotational)
    phi_s: Array  # boundary layer of s = v - v_f [m/s, rad/s]
    filter_time: Array  # (2,) [s]
    v_max: Array  # [m/s] saturation of the commanded v (see common.py)
    w_max: Array  # [rad/s]


class SlidingModeController(FollowerController):
    """Two-level sliding mode: robust l-psi law (level 1) + sliding velocity loop (level 2)."""

    gains: SlidingModeGains
    nominal: NominalModel

    def _reference(self, m: Measurement, received: Array):
        g = self.gains
        e1 = m.l - m.l_d
        e2 = wrap_angle(m.phi + received[0] - m.theta - m.psi_d)  # (8), as in lpsi_velocity
        extra1 = g.rho_v * sat(e1 / g.phi_e)
        extra2 = (g.rho_v / m.l + g.rho_w) * sat(e2 / g.phi_e)
        return lpsi_velocity(m, received, g.k1, g.k2, extra1, extra2, g.v_max, g.w_max)

    def velocity_command(self, state: FilteredVelocityState) -> Array:
        """v_f, the filtered velocity reference the computed-torque loop tracks."""
        return state.v_f

    def initial_state(self, m: Measurement, received: Array) -> FilteredVelocityState:
        return FilteredVelocityState(v_f=self._reference(m, received).v_ref)

    def sampled_update(self, state, state_dot, period, exact_filters):
        return filtered_velocity_update(
            state, state_dot, self.gains.filter_time, period, exact_filters
        )

    def __call__(self, state: FilteredVelocityState, m: Measurement, received: Array):
        g = self.gains
        e1, e2, v_ref = self._reference(m, received)
        v_f_dot = filter_rate(state.v_f, v_ref, g.filter_time)
        s = m.velocity - state.v_f
        robust = g.rho_tau * sat(s / g.phi_s)  # in the B (translational, rotational) channels
        tau = self.nominal.torque(m.velocity, v_f_dot - g.lam * s) - jnp.stack(
            [robust[0] + robust[1], robust[0] - robust[1]]  # B^{-1} = [[1, 1], [1, -1]]
        )
        signals = baseline_signals(e1, e2, v_ref, state.v_f, m.velocity)
        return tau, FilteredVelocityState(v_f=v_f_dot), signals
