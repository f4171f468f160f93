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
from ._adaptation import AdaptationLaw, PaperTanh, RobustTerm, SigmaModification
from ._base import ControllerSignals, FollowerController, Measurement
from ._dsc import filter_rate, filter_step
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
    # the low-pass filtered compensation terms (of zeta1, zeta2), only with a compensation filter
    compensation: Array | None = None


class VirtualControl(NamedTuple):
    e1: Array
    e2: Array
    e3: Array
    alpha: Array


class SecureController(FollowerController):
    """tau_j = -B^{-1} (W_hat^T Phi + k4 e4 + Lambda)  (eq. 23) with adaptation (18), (24).

    `adaptation` and `robust` are the paper's eq. (18) and tanh term unless a variant is chosen
    (control/_adaptation.py); `compensation_filter` > 0 [s] passes the compensation terms of
    zeta through a first-order low-pass filter of that time constant (a state of its own)."""

    gains: SecureGains
    basis: LatticeBasis | CentreBasis
    attack_compensation: bool = eqx.field(static=True, default=True)
    adaptation: AdaptationLaw = SigmaModification()
    robust: RobustTerm = PaperTanh()
    compensation_filter: Array | None = None

    def compensation_terms(self, a_hat: Array, e1: Array, e2: Array, l: Array):
        """The robust terms of zeta (below eq. 16): (that of zeta1, the a_v and a_w ones of
        zeta2)."""
        eps, a_v, a_w = self.gains.eps, a_hat[0], a_hat[1]
        return self.robust(a_v, e1, eps), self.robust(a_v, e2, eps, l), self.robust(a_w, e2, eps)

    def virtual_control(
        self,
        theta_r: Array,
        a_hat: Array,
        m: Measurement,
        received: Array,
        compensation: Array | None = None,
    ) -> VirtualControl:
        """Errors (7)-(9) and the virtual controls alpha (15).

        `received` = (theta_i, v_i, omega_i) as received, possibly corrupted (eq. 5);
        `compensation` = the filtered compensation terms of (zeta1, zeta2), with a filter.
        """
        g = self.gains
        theta_i, v_bar, w_bar = received[0], received[1], received[2]
        psi = m.phi + theta_i - m.theta  # below eq. (4), with the received leader heading
        e1 = m.l - m.l_d  # (7)
        e2 = wrap_angle(psi - m.psi_d)  # (8)
        e3 = theta_r - m.theta  # (9)
        if compensation is None:
            c1, c2v, c2w = self.compensation_terms(a_hat, e1, e2, m.l)
        else:  # the filtered sum of zeta2's two terms stands in for both
            c1, c2v, c2w = compensation[0], compensation[1], jnp.zeros_like(compensation[1])
        zeta1 = (
            g.k1 * e1
            + c1
            - m.l_d_dot  # printed "- l_d": a typo, see the module docstring
            + v_bar * jnp.cos(psi)
        )
        zeta2 = g.k2 * e2 + w_bar - v_bar * jnp.sin(psi) / m.l - m.psi_d_dot + c2v + c2w
        sin_phi, cos_phi = jnp.sin(m.phi), jnp.cos(m.phi)
        alpha1 = zeta1 * cos_phi - m.l * zeta2 * sin_phi  # (15)
        alpha2 = -(zeta1 / m.d) * sin_phi - (m.l / m.d) * zeta2 * cos_phi
        return VirtualControl(e1=e1, e2=e2, e3=e3, alpha=jnp.stack([alpha1, alpha2]))

    def velocity_command(self, state: SecureState) -> Array:
        """alpha_f: the filtered virtual control (10)-(11) that the torque loop (23) makes the
        velocity track, so on a velocity plant e4 = 0 (a perfect inner loop)."""
        return state.alpha_f

    def initial_state(self, m: Measurement, received: Array) -> SecureState:
        """theta_r(0) = theta_j(0), a_hat(0) = 0, W_hat(0) = 0, alpha_f(0) = alpha(0) (and
        the filtered compensation 0, its value at a_hat = 0)."""
        a_hat = jnp.zeros(2)
        vc = self.virtual_control(m.theta, a_hat, m, received)
        filtered = None if self.compensation_filter is None else jnp.zeros(2)
        return SecureState(
            theta_r=m.theta,
            alpha_f=vc.alpha,
            a_hat=a_hat,
            W=jnp.zeros((2, self.basis.size)),
            compensation=filtered,
        )

    def sampled_update(
        self,
        state: SecureState,
        state_dot: SecureState,
        period: float | Array,
        exact_filters: bool,
    ) -> SecureState:
        """Forward Euler for theta_r, a_hat and W; the DSC filter (11) and the compensation
        filter exactly under the held input when `exact_filters`."""
        euler = super().sampled_update(state, state_dot, period, exact_filters)
        if not exact_filters:
            return euler
        compensation = euler.compensation
        if state.compensation is not None and self.compensation_filter is not None:
            assert state_dot.compensation is not None  # a filtered state has a rate
            compensation = filter_step(
                state.compensation, state_dot.compensation, self.compensation_filter, period
            )
        alpha_f = filter_step(state.alpha_f, state_dot.alpha_f, self.gains.filter_time, period)
        return eqx.tree_at(
            lambda s: (s.alpha_f, s.compensation), euler, (alpha_f, compensation),
            is_leaf=lambda x: x is None,
        )  # fmt: skip

    def __call__(
        self, state: SecureState, m: Measurement, received: Array
    ) -> tuple[Array, SecureState, ControllerSignals]:
        """Torque (right, left), the controller state's time derivative, recorded signals."""
        g = self.gains
        vc = self.virtual_control(state.theta_r, state.a_hat, m, received, state.compensation)
        e1, e2, e3, alpha = vc
        theta_r_dot = alpha[1] - g.k3 * e3  # (16)
        if self.attack_compensation:  # (18), or the chosen variant
            drive = jnp.stack([jnp.abs(e1) + jnp.abs(e2) / m.l, jnp.abs(e2)])
            a_hat_dot = self.adaptation.rate(
                state.a_hat,
                drive,
                jnp.stack([g.gamma_v, g.gamma_w]),
                jnp.stack([g.sigma_1, g.sigma_2]),
            )
        else:
            a_hat_dot = jnp.zeros(2)
        if state.compensation is None or self.compensation_filter is None:
            compensation_dot = None
        else:  # the first-order filter T c_f' = c - c_f on the unfiltered terms
            c1, c2v, c2w = self.compensation_terms(state.a_hat, e1, e2, m.l)
            raw = jnp.stack([c1, c2v + c2w])
            compensation_dot = (raw - state.compensation) / self.compensation_filter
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
        state_dot = SecureState(
            theta_r=theta_r_dot,
            alpha_f=alpha_f_dot,
            a_hat=a_hat_dot,
            W=W_dot,
            compensation=compensation_dot,
        )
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
