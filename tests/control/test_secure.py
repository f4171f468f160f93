"""The secure controller (eqs. 7-24) against the paper's formulas, re-typed here in numpy.

zeta1, zeta2 (below eq. 16), with the printed "- l_d" in zeta1 read as "- l_d'" (the step
(14) -> (17) needs the derivative; see src/phalanx/control/secure.py):

    zeta1 = k1 e1 + a_v tanh(a_v e1/eps) - l_d' + v_bar cos psi
    zeta2 = k2 e2 + w_bar - v_bar sin(psi)/l - psi_d' + (a_v/l) tanh(a_v e2/(eps l))
            + a_w tanh(a_w e2/eps)

The virtual control (15) is built so that, in (14),
    -alpha1 cos phi + d alpha2 sin phi = -zeta1,   (alpha1 sin phi + d alpha2 cos phi)/l = -zeta2.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from phalanx.control._rbf import CentreBasis
from phalanx.control._secure import Measurement, SecureController, SecureGains, SecureState
from phalanx.robots._dynamics import input_matrix_B

N_H = 5  # a small RBF basis: the controller's algebra does not depend on its size

# ----------------------------------------------------------------------------- building blocks


def make_gains(**overrides) -> SecureGains:
    values = dict(
        k1=1.7,
        k2=2.3,
        k3=0.9,
        k4=3.1,
        gamma_v=0.8,
        gamma_w=1.3,
        gamma_1=4.0,
        gamma_2=6.0,
        sigma_1=0.05,
        sigma_2=0.07,
        sigma_3=0.11,
        sigma_4=0.13,
        filter_time=(0.05, 0.08),
        eps=0.4,
    )
    values.update(overrides)
    return SecureGains(**{k: jnp.asarray(v, dtype=jnp.float64) for k, v in values.items()})


def make_controller(gains=None, centres=None, compensation=True) -> SecureController:
    centres = np.zeros((N_H, 6)) if centres is None else centres
    basis = CentreBasis(centres_=jnp.asarray(centres), width=jnp.asarray(2.0))
    return SecureController(
        gains=make_gains() if gains is None else gains,
        basis=basis,
        attack_compensation=compensation,
    )


def make_measurement(**kw) -> Measurement:
    return Measurement(**{k: jnp.asarray(v, dtype=jnp.float64) for k, v in kw.items()})


virtual_control = eqx.filter_jit(
    lambda ctrl, theta_r, a_hat, m, received: ctrl.virtual_control(theta_r, a_hat, m, received)
)
control = eqx.filter_jit(lambda ctrl, state, m, received: ctrl(state, m, received))


def paper_zeta(g: dict, m: dict, received, a_hat):
    """zeta1, zeta2, psi, e1, e2 re-typed from the paper (with l_d' in zeta1)."""
    theta_i, v_bar, w_bar = received
    a_v, a_w = a_hat
    l, phi = m["l"], m["phi"]
    psi = phi + theta_i - m["theta"]
    e1 = l - m["l_d"]
    e2 = math.remainder(psi - m["psi_d"], 2 * math.pi)
    eps = g["eps"]
    zeta1 = g["k1"] * e1 + a_v * math.tanh(a_v * e1 / eps) - m["l_d_dot"] + v_bar * math.cos(psi)
    zeta2 = (
        g["k2"] * e2
        + w_bar
        - v_bar * math.sin(psi) / l
        - m["psi_d_dot"]
        + (a_v / l) * math.tanh(a_v * e2 / (eps * l))
        + a_w * math.tanh(a_w * e2 / eps)
    )
    return zeta1, zeta2, psi, e1, e2


def paper_alpha(zeta1, zeta2, l, phi, d):
    """Eq. (15)."""
    a1 = zeta1 * math.cos(phi) - l * zeta2 * math.sin(phi)
    a2 = -(zeta1 / d) * math.sin(phi) - (l / d) * zeta2 * math.cos(phi)
    return np.array([a1, a2])


def gains_dict(gains: SecureGains) -> dict:
    return {k: np.asarray(v) for k, v in vars(gains).items()}


# ---------------------------------------------------------------------------------- strategies

measurements = st.fixed_dictionaries(
    dict(
        l=st.floats(0.5, 5.0),
        phi=st.floats(-math.pi, math.pi),
        theta=st.floats(-math.pi, math.pi),
        velocity=st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)),
        d=st.floats(0.1, 1.0),
        l_d=st.floats(0.5, 5.0),
        psi_d=st.floats(-math.pi, math.pi),
        l_d_dot=st.floats(-1.0, 1.0),
        psi_d_dot=st.floats(-1.0, 1.0),
    )
)
received_data = st.tuples(st.floats(-math.pi, math.pi), st.floats(-2.0, 2.0), st.floats(-2, 2))
attack_estimates = st.tuples(st.floats(0.0, 2.0), st.floats(0.0, 2.0))
gain_sets = st.fixed_dictionaries(
    dict(k1=st.floats(0.1, 5.0), k2=st.floats(0.1, 5.0), eps=st.floats(0.05, 2.0))
)


# --------------------------------------------------------------------- virtual control, eq. (15)


@settings(max_examples=150, deadline=None)
@given(measurements, received_data, attack_estimates, gain_sets, st.floats(-math.pi, math.pi))
def test_virtual_control_cancellation_identities(m, received, a_hat, gk, theta_r):
    ctrl = make_controller(gains=make_gains(**gk))
    vc = virtual_control(
        ctrl, jnp.asarray(theta_r), jnp.asarray(a_hat), make_measurement(**m), jnp.asarray(received)
    )
    alpha1, alpha2 = (float(a) for a in vc.alpha)
    zeta1, zeta2, _, e1, e2 = paper_zeta(gains_dict(ctrl.gains), m, received, a_hat)
    # At e2 = +-pi the wrap to (-pi, pi] may round to either end (1 ulp decides), and zeta2 is
    # linear in e2: the two implementations then differ by 2 pi k2, both correct.
    assume(abs(e2) < math.pi - 1e-9)
    l, phi, d = m["l"], m["phi"], m["d"]
    # |alpha| <= (|zeta1| + l |zeta2|)/d <~ (20 + 5 * 25)/0.1 ~ 1.5e3, so the cancellations below
    # lose ~1e-13 absolutely; 1e-9 is tiny against the O(0.1..10) effect of any wrong term.
    lhs1 = -alpha1 * math.cos(phi) + d * alpha2 * math.sin(phi)
    lhs2 = (alpha1 * math.sin(phi) + d * alpha2 * math.cos(phi)) / l
    assert lhs1 == pytest.approx(-zeta1, abs=1e-9)
    assert lhs2 == pytest.approx(-zeta2, abs=1e-9)
    # and the errors (7)-(9)
    assert float(vc.e1) == pytest.approx(e1, abs=1e-12)
    assert float(vc.e2) == pytest.approx(e2, abs=1e-12)
    assert float(vc.e3) == pytest.approx(theta_r - m["theta"], abs=1e-12)


BASE = dict(
    l=2.0,
    phi=0.7,
    theta=0.2,
    velocity=(1.0, 0.1),
    d=0.4,
    l_d=3.0,
    psi_d=0.5,
    l_d_dot=0.0,
    psi_d_dot=0.0,
)
RECEIVED = jnp.array([0.4, 1.2, 0.3])


def _alpha(ctrl, a_hat=(0.0, 0.0), **changes) -> np.ndarray:
    m = make_measurement(**{**BASE, **changes})
    return np.asarray(
        virtual_control(ctrl, jnp.asarray(0.2), jnp.asarray(a_hat), m, RECEIVED).alpha
    )


def test_zeta1_uses_l_d_dot_not_l_d():
    """The printed zeta1 has "- l_d"; the implemented one must have "- l_d'".

    With k1 = 0 and a_hat = 0, e1 = l - l_d enters neither zeta1 nor zeta2, so with the
    derivative form alpha does not depend on the value of l_d at all (with the printed form,
    moving l_d from 3 to 5 would move zeta1 by -2 and alpha1 by -2 cos phi). It does depend on
    l_d': dalpha/dl_d' = dalpha/dzeta1 * (-1) = (-cos phi, sin phi / d).
    """
    ctrl = make_controller(gains=make_gains(k1=0.0))
    np.testing.assert_allclose(_alpha(ctrl, l_d=5.0), _alpha(ctrl, l_d=3.0), rtol=0, atol=1e-14)
    np.testing.assert_allclose(_alpha(ctrl, l_d=0.5), _alpha(ctrl, l_d=3.0), rtol=0, atol=1e-14)
    shift = _alpha(ctrl, l_d_dot=0.5) - _alpha(ctrl, l_d_dot=0.0)
    phi, d = BASE["phi"], BASE["d"]
    np.testing.assert_allclose(
        shift, 0.5 * np.array([-math.cos(phi), math.sin(phi) / d]), atol=1e-13
    )


def test_l_d_enters_only_through_e1():
    """With k1 > 0 (a_hat = 0), a change of l_d acts exactly like the change of e1 = l - l_d:
    zeta1 moves by -k1 * dl_d, nothing else (the printed form would add another -dl_d)."""
    k1 = 1.7
    ctrl = make_controller(gains=make_gains(k1=k1))
    shift = _alpha(ctrl, l_d=3.5) - _alpha(ctrl, l_d=3.0)
    phi, d = BASE["phi"], BASE["d"]
    expected = -k1 * 0.5 * np.array([math.cos(phi), -math.sin(phi) / d])
    np.testing.assert_allclose(shift, expected, atol=1e-13)


# ----------------------------------------------------------------- full controller: (16)-(24)


def _random_state(rng: np.random.Generator, alpha: np.ndarray) -> SecureState:
    return SecureState(
        theta_r=jnp.asarray(rng.uniform(-math.pi, math.pi)),
        alpha_f=jnp.asarray(alpha + rng.uniform(-0.5, 0.5, 2)),
        a_hat=jnp.asarray(rng.uniform(0.0, 2.0, 2)),
        W=jnp.asarray(rng.normal(size=(2, N_H))),
    )


def _setup(m, received, seed, compensation=True, a_hat=None):
    """A controller whose RBF centres sit near this input X (so Phi is O(0.1..1), not 0)."""
    rng = np.random.default_rng(seed)
    gains = make_gains()
    g = gains_dict(gains)
    state0 = _random_state(rng, np.zeros(2))
    if a_hat is not None:
        state0 = eqx.tree_at(lambda s: s.a_hat, state0, jnp.asarray(a_hat, dtype=jnp.float64))
    a_hat_np = np.asarray(state0.a_hat)
    zeta1, zeta2, _, e1, e2 = paper_zeta(g, m, received, a_hat_np)
    alpha = paper_alpha(zeta1, zeta2, m["l"], m["phi"], m["d"])
    alpha_f = alpha + rng.uniform(-0.5, 0.5, 2)
    state = eqx.tree_at(lambda s: s.alpha_f, state0, jnp.asarray(alpha_f))
    v = np.asarray(m["velocity"])
    e4 = v - alpha_f
    x = np.concatenate([v, alpha_f - alpha, e4])  # X_j = (v_j, omega_j = alpha_f - alpha, e4)
    centres = x + rng.uniform(-1.0, 1.0, (N_H, 6))
    ctrl = make_controller(gains=gains, centres=centres, compensation=compensation)
    phi_basis = np.exp(-np.sum((x - centres) ** 2, axis=1) / 2.0)
    e3 = float(state.theta_r) - m["theta"]
    ref = dict(g=g, e1=e1, e2=e2, e3=e3, e4=e4, alpha=alpha, alpha_f=alpha_f, phi_basis=phi_basis)
    return ctrl, state, ref


@settings(max_examples=60, deadline=None)
@given(measurements, received_data, st.integers(0, 2**32 - 1))
def test_torque_and_update_laws(m, received, seed):
    ctrl, state, ref = _setup(m, received, seed)
    # e2 = +-pi: the wrap may give either end (math.remainder -pi, the controller's (-pi, pi]
    # +pi), both correct; the boundary has its own test (hypothesis found theta = pi, phi = 0)
    assume(abs(ref["e2"]) < math.pi - 1e-9)
    tau, rates, sig = control(ctrl, state, make_measurement(**m), jnp.asarray(received))
    g, e1, e2, e3, e4 = ref["g"], ref["e1"], ref["e2"], ref["e3"], ref["e4"]
    phi_basis, alpha = ref["phi_basis"], ref["alpha"]
    l, phi, d = m["l"], m["phi"], m["d"]
    W = np.asarray(state.W)

    # Lambda below (24), B^{-1} = [[1, 1], [1, -1]] and the torque (23)
    lam = np.array(
        [
            -e1 * math.cos(phi) + (e2 / l) * math.sin(phi),
            d * e1 * math.sin(phi) + (d / l) * e2 * math.cos(phi) - e3,
        ]
    )
    b_inv = np.array([[1.0, 1.0], [1.0, -1.0]])
    np.testing.assert_allclose(b_inv @ np.asarray(input_matrix_B()), np.eye(2), atol=1e-15)
    expected_tau = -b_inv @ (W @ phi_basis + g["k4"] * e4 + lam)
    # |alpha| up to ~1e3 (see above) enters e4: relative 1e-10 of that scale is ample
    scale = 1.0 + np.abs(W @ phi_basis).max() + g["k4"] * np.abs(e4).max() + np.abs(lam).max()
    np.testing.assert_allclose(np.asarray(tau), expected_tau, rtol=0, atol=1e-11 * scale)
    np.testing.assert_allclose(np.asarray(sig.rbf_out), W @ phi_basis, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.asarray(sig.alpha), alpha, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(np.asarray(sig.e4), e4, rtol=1e-10, atol=1e-10)

    # (24): W_n' = gamma_n Phi e4_n - gamma_n sigma_{n+2} W_n
    gam = np.array([g["gamma_1"], g["gamma_2"]])
    sig_w = np.array([g["sigma_3"], g["sigma_4"]])
    expected_W = gam[:, None] * (phi_basis[None, :] * e4[:, None]) - (gam * sig_w)[:, None] * W
    W_scale = 1.0 + np.abs(expected_W).max()
    np.testing.assert_allclose(np.asarray(rates.W), expected_W, rtol=0, atol=1e-11 * W_scale)

    # (16) theta_r' = alpha2 - k3 e3; the DSC filter's rate (alpha - alpha_f)/Gamma
    assert float(rates.theta_r) == pytest.approx(alpha[1] - g["k3"] * e3, rel=1e-10, abs=1e-9)
    np.testing.assert_allclose(
        np.asarray(rates.alpha_f),
        (alpha - ref["alpha_f"]) / g["filter_time"],
        rtol=1e-10,
        atol=1e-9,
    )

    # (18) with compensation
    a_v, a_w = np.asarray(state.a_hat)
    expected_a = [
        g["gamma_v"] * (abs(e1) + abs(e2) / l) - g["gamma_v"] * g["sigma_1"] * a_v,
        g["gamma_w"] * abs(e2) - g["gamma_w"] * g["sigma_2"] * a_w,
    ]
    np.testing.assert_allclose(np.asarray(rates.a_hat), expected_a, rtol=1e-12, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(measurements, received_data, st.integers(0, 2**32 - 1))
def test_no_attack_compensation_freezes_a_hat(m, received, seed):
    args = (make_measurement(**m), jnp.asarray(received))
    ctrl, state, ref = _setup(m, received, seed, compensation=False, a_hat=(0.0, 0.0))
    tau, rates, _ = control(ctrl, state, *args)
    np.testing.assert_array_equal(np.asarray(rates.a_hat), [0.0, 0.0])
    # the switch only stops the adaptation: the same controller with it on adapts (e1 != 0) ...
    on = SecureController(gains=ctrl.gains, basis=ctrl.basis, attack_compensation=True)
    tau_on, rates_on, _ = control(on, state, *args)
    g = ref["g"]
    expected = [
        g["gamma_v"] * (abs(ref["e1"]) + abs(ref["e2"]) / m["l"]),
        g["gamma_w"] * abs(ref["e2"]),
    ]
    np.testing.assert_allclose(np.asarray(rates_on.a_hat), expected, rtol=1e-12, atol=1e-12)
    # ... and with a_hat = 0 produces the same torque
    np.testing.assert_allclose(np.asarray(tau_on), np.asarray(tau), rtol=1e-13, atol=1e-13)


def test_initial_state():
    ctrl = make_controller()
    m = make_measurement(**BASE)
    s0 = eqx.filter_jit(lambda c, m, r: c.initial_state(m, r))(ctrl, m, RECEIVED)
    assert float(s0.theta_r) == BASE["theta"]
    np.testing.assert_array_equal(np.asarray(s0.a_hat), [0.0, 0.0])
    np.testing.assert_array_equal(np.asarray(s0.W), np.zeros((2, N_H)))
    # alpha_f(0) = alpha(0), computed with theta_r = theta (e3 = 0) and a_hat = 0
    np.testing.assert_allclose(np.asarray(s0.alpha_f), _alpha(ctrl), rtol=1e-14)


def test_virtual_control_at_the_wrap_boundary():
    """The example hypothesis found: psi - psi_d one ulp inside -pi. Either end of (-pi, pi] is
    the same angle; the controller's e2 is one of them."""
    m = dict(BASE, l=1.0, phi=0.0, theta=math.nextafter(math.pi, 0.0), psi_d=0.0)
    ctrl = make_controller()
    vc = virtual_control(ctrl, jnp.asarray(0.0), jnp.zeros(2), make_measurement(**m),
                         jnp.asarray((0.0, 0.0, 0.0)))  # fmt: skip
    assert abs(float(vc.e2)) == pytest.approx(math.pi, abs=1e-12)
    assert -math.pi < float(vc.e2) <= math.pi
