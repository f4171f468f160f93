"""The paper's adaptive secure formation controller, eqs. (7)-(24), for one follower j.

Notation: the paper calls both the follower's angular velocity and the DSC filter error
"omega_j"; here the filter error alpha_f - alpha (eq. 11) is `filter_error`. It also calls two
things zeta_j; here zeta1, zeta2 are the auxiliary signals of eq. (15) and the constant of (22)
does not appear (it only enters the proof). Typos resolved (docs/equations.md):
  * zeta1 as printed contains "- l_d"; the Lyapunov step (14) -> (17) needs "- l_d'".
  * e2 is wrapped to (-pi, pi] so that a heading difference of 2 pi is no error.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
from jax import Array

from ..formation._geometry import wrap_angle
from ._base import ControllerSignals, FollowerController, Measurement
from ._dsc import filter_rate
from ._rbf import CentreBasis, LatticeBasis


class SecureGains(eqx.Module):
    """Design parameters of Section 4 (per follower; leaves may carry a follower axis)."""

    k1: Array
    k2: Array
    k3: Array
    k4: Array
    gamma_v: Array
    gamma_w: Array
    gamma_1: Array
    gamma_2: Array
    sigma_1: Array
    sigma_2: Array
    sigma_3: Array
    sigma_4: Array
    filter_time: Array  # diagonal of Gamma, (..., 2)
    eps: Array


class SecureState(eqx.Module):
    """Controller states, integrated with the plant."""

    theta_r: Array  # reference orientation, eq. (16)
    alpha_f: Array  # DSC-filtered virtual control, (2,)
    a_hat: Array  # attack-bound estimates (a_hat_v, a_hat_w), eq. (18)
    W: Array  # RBFN weights (W_1, W_2), (2, N_h), eq. (24)


class VirtualControl(NamedTuple):
    e1: Array
    e2: Array
    e3: Array
    alpha: Array


class SecureController(FollowerController):
    """tau_j = -B^{-1} (W_hat^T Phi + k4 e4 + Lambda)  (eq. 23) with adaptation (18), (24)."""

    gains: SecureGains
    basis: LatticeBasis | CentreBasis
    attack_compensation: bool = eqx.field(static=True, default=True)

    def virtual_control(
        self, theta_r: Array, a_hat: Array, m: Measurement, received: Array
    ) -> VirtualControl:
        """Errors (7)-(9) and the virtual controls alpha (15).

        `received` = (theta_i, v_i, omega_i) as received, possibly corrupted (eq. 5).
        """
        g = self.gains
        theta_i, v_bar, w_bar = received[0], received[1], received[2]
        psi = m.phi + theta_i - m.theta  # below eq. (4), with the received leader heading
        e1 = m.l - m.l_d  # (7)
        e2 = wrap_angle(psi - m.psi_d)  # (8)
        e3 = theta_r - m.theta  # (9)
        a_v, a_w = a_hat[0], a_hat[1]
        zeta1 = (
            g.k1 * e1
            + a_v * jnp.tanh(a_v * e1 / g.eps)
            - m.l_d_dot  # printed "- l_d": a typo, see the module docstring
            + v_bar * jnp.cos(psi)
        )
        zeta2 = (
            g.k2 * e2
            + w_bar
            - v_bar * jnp.sin(psi) / m.l
            - m.psi_d_dot
            + (a_v / m.l) * jnp.tanh(a_v * e2 / (g.eps * m.l))
            + a_w * jnp.tanh(a_w * e2 / g.eps)
        )
        sin_phi, cos_phi = jnp.sin(m.phi), jnp.cos(m.phi)
        alpha1 = zeta1 * cos_phi - m.l * zeta2 * sin_phi  # (15)
        alpha2 = -(zeta1 / m.d) * sin_phi - (m.l / m.d) * zeta2 * cos_phi
        return VirtualControl(e1=e1, e2=e2, e3=e3, alpha=jnp.stack([alpha1, alpha2]))

    def velocity_command(self, state: SecureState) -> Array:
        """alpha_f: the filtered virtual control (10)-(11) that the torque loop (23) makes the
        velocity track, so on a velocity plant e4 = 0 (a perfect inner loop)."""
        return state.alpha_f

    def initial_state(self, m: Measurement, received: Array) -> SecureState:
        """theta_r(0) = theta_j(0), a_hat(0) = 0, W_hat(0) = 0, alpha_f(0) = alpha(0)."""
        a_hat = jnp.zeros(2)
        vc = self.virtual_control(m.theta, a_hat, m, received)
        return SecureState(
            theta_r=m.theta, alpha_f=vc.alpha, a_hat=a_hat, W=jnp.zeros((2, self.basis.size))
        )

    def __call__(
        self, state: SecureState, m: Measurement, received: Array
    ) -> tuple[Array, SecureState, ControllerSignals]:
        """Torque (right, left), the controller state's time derivative, recorded signals."""
        g = self.gains
        vc = self.virtual_control(state.theta_r, state.a_hat, m, received)
        e1, e2, e3, alpha = vc
        theta_r_dot = alpha[1] - g.k3 * e3  # (16)
        if self.attack_compensation:  # (18)
            a_hat_dot = jnp.stack(
                [
                    g.gamma_v * (jnp.abs(e1) + jnp.abs(e2) / m.l)
                    - g.gamma_v * g.sigma_1 * state.a_hat[0],
                    g.gamma_w * jnp.abs(e2) - g.gamma_w * g.sigma_2 * state.a_hat[1],
                ]
            )
        else:
            a_hat_dot = jnp.zeros(2)
        alpha_f_dot = filter_rate(state.alpha_f, alpha, g.filter_time)
        filter_error = state.alpha_f - alpha  # (11), the paper's second "omega_j"
        e4 = m.velocity - state.alpha_f  # (10)
        x = jnp.concatenate([m.velocity, filter_error, e4])  # RBFN input X_j
        phi_basis = self.basis(x)
        rbf_out = state.W @ phi_basis  # (W_1^T Phi, W_2^T Phi)
        sin_phi, cos_phi = jnp.sin(m.phi), jnp.cos(m.phi)
        lam = jnp.stack(  # Lambda_j below (24)
            [
                -e1 * cos_phi + (e2 / m.l) * sin_phi,
                m.d * e1 * sin_phi + (m.d / m.l) * e2 * cos_phi - e3,
            ]
        )
        u = rbf_out + g.k4 * e4 + lam
        tau = -jnp.stack([u[0] + u[1], u[0] - u[1]])  # (23), B^{-1} = [[1, 1], [1, -1]]
        rates = jnp.stack([g.gamma_1, g.gamma_2])[:, None]
        leaks = jnp.stack([g.sigma_3, g.sigma_4])[:, None]
        W_dot = rates * phi_basis[None, :] * e4[:, None] - rates * leaks * state.W  # (24)
        state_dot = SecureState(theta_r=theta_r_dot, alpha_f=alpha_f_dot, a_hat=a_hat_dot, W=W_dot)
        signals = ControllerSignals(
            e1=e1,
            e2=e2,
            e3=e3,
            theta_r=state.theta_r,
            a_hat=state.a_hat,
            alpha=alpha,
            alpha_f=state.alpha_f,
            e4=e4,
            rbf_out=rbf_out,
            W_norm=jnp.linalg.norm(state.W, axis=-1),
        )
        return tau, state_dot, signals
