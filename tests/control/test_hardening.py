"""The secure controller's hardening options (control/_adaptation.py, docs/hardening.md): each
adaptation law and robust term against its formula re-typed in numpy, the properties its
Lyapunov argument relies on, the compensation filter, and the scenario keys that select them.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import phalanx as px
from phalanx.control import _adaptation as adapt
from phalanx.control._secure import SecureController

from .test_secure import BASE, RECEIVED, make_controller, make_gains, make_measurement

KAPPA = 0.2785  # Lemma 1, eq. (6)

pairs = st.tuples(st.floats(0.0, 20.0), st.floats(0.0, 20.0))
positive_pairs = st.tuples(st.floats(0.05, 5.0), st.floats(0.05, 5.0))
gammas = st.tuples(st.floats(0.1, 10.0), st.floats(0.1, 10.0))
sigmas = st.tuples(st.floats(1e-4, 0.1), st.floats(1e-4, 0.1))


def arr(x) -> jax.Array:
    return jnp.asarray(x, dtype=jnp.float64)


# ------------------------------------------------------------------------- adaptation laws


@settings(max_examples=80, deadline=None)
@given(pairs, pairs, gammas, sigmas, positive_pairs)
def test_each_law_is_its_formula(a_hat, y, gamma, sigma, prior):
    a, y_, g, s, p = map(np.asarray, (a_hat, y, gamma, sigma, prior))
    args = (arr(a), arr(y_), arr(g), arr(s))
    rate = {
        "sigma": adapt.SigmaModification().rate(*args),
        "sigma-prior": adapt.SigmaToPrior(arr(p)).rate(*args),
        "e-mod": adapt.EModification(arr(p)).rate(*args),
        "dead-zone": adapt.DeadZone(arr(p)).rate(*args),
    }
    expected = {
        "sigma": g * y_ - g * s * a,  # (18)
        "sigma-prior": g * (y_ - s * (a - p)),
        "e-mod": g * y_ * (1 - a / p),
        "dead-zone": g * (y_ - p * np.tanh(y_ / p)) - g * s * a,
    }
    for law, value in rate.items():
        np.testing.assert_allclose(np.asarray(value), expected[law], rtol=1e-12, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.05, 5.0))
def test_the_dead_zone_is_below_the_drive_by_at_most_its_width(y, delta):
    dz = float(adapt.DeadZone(arr([delta])).rate(arr([0.0]), arr([y]), arr([1.0]), arr([0.0]))[0])
    assert 0.0 <= dz <= y + 1e-15
    assert y - dz <= delta * (1 + 1e-12)  # the residual a~ (y - dz) <= |a~| delta
    if 1e-3 * delta < y < 0.1 * delta:  # inside the zone it is cubic: y^3 / (3 delta^2)
        assert dz == pytest.approx(y**3 / (3 * delta**2), rel=0.01)


def _projection(a_max, tol=0.2):
    return adapt.Projection(arr([a_max]), arr(tol))


@settings(max_examples=150, deadline=None)
@given(
    st.floats(0.1, 5.0),  # a_max
    st.floats(0.0, 1.0),  # a_hat / a_max
    st.floats(0.0, 10.0),  # drive
    st.floats(0.0, 1.0),  # true bound / (a_max / sqrt(1 + tol)): the prior holds
    st.floats(0.05, 1.0),  # tolerance
)
def test_projection_only_helps_the_lyapunov_function(a_max, frac, y, bar_frac, tol):
    """Lavretsky-Gibson: (a_hat - a_bar) (Proj(y) - y) <= 0 whenever the true bound a_bar lies
    in the inner set f <= 0 (a_bar <= a_max / sqrt(1 + tol)), so the paper's V' (a~ = a_bar -
    a_hat enters as -a~ a_hat'/gamma) only gets more negative."""
    proj = _projection(a_max, tol)
    a_hat = frac * a_max
    a_bar = bar_frac * a_max / math.sqrt(1 + tol)
    args = (arr([a_hat]), arr([y]), arr([1.0]), arr([0.01]))
    raw = float(adapt.SigmaModification().rate(*args)[0])
    projected = float(proj.rate(*args)[0])
    assert (a_hat - a_bar) * (projected - raw) <= 1e-12
    # inside the inner set nothing changes; on the boundary it cannot grow
    if (1 + tol) * a_hat**2 <= a_max**2:
        assert projected == raw
    if frac == 1.0:
        assert projected <= 1e-12


def test_projection_keeps_a_hat_below_its_bound_under_any_drive():
    """Integrate a_hat' = Proj(gamma y) with a huge drive: a_hat approaches a_max, never above."""
    proj = _projection(1.2)
    dt = 1e-4

    def step(a, _):  # one Euler step; the 20 000 of them compiled once (op by op: ~1 min)
        a = a + dt * proj.rate(a, arr([10.0]), arr([5.0]), arr([0.002]))
        return a, a[0]

    # 2 s at gamma y = 50 /s: 100x what reaches 1.2 without projection; every step is checked
    _, path = jax.lax.scan(step, jnp.zeros(1), length=20_000)
    peak = max(0.0, float(jnp.max(path)))
    assert 1.1 < peak <= 1.2 + 1e-9


# ------------------------------------------------------------------------------ robust terms


@settings(max_examples=150, deadline=None)
@given(st.floats(0.0, 20.0), st.floats(-2.0, 2.0), st.floats(1e-3, 2.0), st.floats(1.0, 500.0))
def test_capped_slope_is_the_tanh_term_with_eps_eff(a, e, eps, g):
    capped = adapt.CappedSlope(arr(g))
    eps_eff = eps + a * a / g
    assert float(capped(arr(a), arr(e), arr(eps))) == pytest.approx(
        a * math.tanh(a * e / eps_eff), rel=1e-12, abs=1e-300
    )
    assert float(capped(arr(a), arr(e), arr(eps), arr(3.0))) == pytest.approx(
        (a / 3.0) * math.tanh(a * e / (eps_eff * 3.0)), rel=1e-12, abs=1e-300
    )
    # Lemma 1 with eps_eff: 0 <= |a e| - a e tanh(a e / eps_eff) <= kappa eps_eff
    residual = abs(a * e) - a * e * math.tanh(a * e / eps_eff)
    assert -1e-12 <= residual <= KAPPA * eps_eff + 1e-12


@settings(max_examples=100, deadline=None)
@given(st.floats(0.01, 50.0), st.floats(1e-3, 2.0), st.floats(1.0, 500.0))
def test_capped_slope_stays_below_its_cap_and_the_paper_term_does_not(a, eps, g):
    slope = jax.grad(lambda e, term: term(arr(a), e, arr(eps)))
    capped = float(slope(arr(0.0), adapt.CappedSlope(arr(g))))
    paper = float(slope(arr(0.0), adapt.PaperTanh()))
    assert paper == pytest.approx(a * a / eps, rel=1e-10)  # the paper's a^2/eps
    assert capped == pytest.approx(a * a * g / (eps * g + a * a), rel=1e-10)
    assert capped < g and capped <= paper * (1 + 1e-12)


# -------------------------------------------------------------- the controller with options


def _with(ctrl: SecureController, **fields) -> SecureController:
    return eqx.tree_at(
        lambda c: [getattr(c, k) for k in fields],
        ctrl,
        list(fields.values()),
        is_leaf=lambda x: x is None,
    )


control = eqx.filter_jit(lambda ctrl, state, m, received: ctrl(state, m, received))


def _state(ctrl, a_hat=(1.5, 0.7)):
    m = make_measurement(**BASE)
    state = eqx.filter_jit(lambda c, m, r: c.initial_state(m, r))(ctrl, m, RECEIVED)
    return eqx.tree_at(lambda s: s.a_hat, state, arr(a_hat)), m


def test_a_law_changes_only_a_hat_dot():
    paper = make_controller()
    law = adapt.SigmaToPrior(arr([1.0, 1.0]))
    other = _with(paper, adaptation=law)
    state, m = _state(paper)
    tau_p, rates_p, _ = control(paper, state, m, RECEIVED)
    tau_o, rates_o, _ = control(other, state, m, RECEIVED)
    np.testing.assert_array_equal(np.asarray(tau_o), np.asarray(tau_p))
    np.testing.assert_array_equal(np.asarray(rates_o.W), np.asarray(rates_p.W))
    g = make_gains()
    shift = np.array([g.gamma_v * g.sigma_1, g.gamma_w * g.sigma_2]) * 1.0  # gamma sigma a_0
    np.testing.assert_allclose(
        np.asarray(rates_o.a_hat) - np.asarray(rates_p.a_hat), shift, rtol=1e-10
    )


def test_the_compensation_filter_is_a_first_order_lag_on_the_terms():
    paper = make_controller()
    filtered = _with(paper, compensation_filter=arr(0.05))
    state, m = _state(filtered)
    assert state.compensation is not None
    np.testing.assert_array_equal(np.asarray(state.compensation), [0.0, 0.0])  # c(0) at a_hat=0
    held = eqx.tree_at(lambda s: s.compensation, state, arr([0.3, -0.2]))
    _, rates, sig = control(filtered, held, m, RECEIVED)
    # the raw terms, from the unfiltered controller's algebra
    vc = paper.virtual_control(held.theta_r, held.a_hat, m, RECEIVED)
    c1, c2v, c2w = paper.compensation_terms(held.a_hat, vc.e1, vc.e2, m.l)
    raw = np.array([float(c1), float(c2v + c2w)])
    np.testing.assert_allclose(
        np.asarray(rates.compensation), (raw - [0.3, -0.2]) / 0.05, rtol=1e-12
    )
    # zeta uses the filtered terms: alpha is that of the paper's zeta with c_f in place of c
    with_cf = paper.virtual_control(held.theta_r, held.a_hat, m, RECEIVED, arr([0.3, -0.2]))
    np.testing.assert_allclose(np.asarray(sig.alpha), np.asarray(with_cf.alpha), rtol=1e-12)
    assert not np.allclose(np.asarray(sig.alpha), np.asarray(vc.alpha))
    # and without a filter the state has no such leaf (the paper's state is unchanged)
    assert _state(paper)[0].compensation is None


# ------------------------------------------------------------------------ the scenario keys


def test_secure_hardened_is_a_kind_with_the_recommended_defaults():
    scn = px.load_scenario("paper-sine", set={"controller": {"kind": "secure-hardened"}})
    spec = scn.controller
    assert (spec.adaptation, spec.robust, spec.prior_bound) == ("projection", "capped-slope",
                                                                [1.2, 1.2])  # fmt: skip
    assert (spec.k4, spec.eps, spec.slope_max) == (15.0, 0.001, 100.0)
    # everything else is the paper's
    paper = px.load_scenario("paper-sine").controller
    same = ("k1", "k2", "k3", "gamma_v", "gamma_w", "gamma_1", "gamma_2", "sigma_1", "sigma_2",
            "sigma_3", "sigma_4", "filter_time", "rbf")  # fmt: skip
    assert all(getattr(spec, k) == getattr(paper, k) for k in same)


@pytest.mark.parametrize("law", ["sigma-prior", "e-mod", "projection"])
def test_a_law_with_a_prior_needs_the_prior(law):
    with pytest.raises(px.ScenarioError, match=r"controller.*prior_bound") as err:
        px.load_scenario("paper-sine", set={"controller.adaptation": law})
    assert law in str(err.value)
    px.load_scenario(
        "paper-sine", set={"controller.adaptation": law, "controller.prior_bound": [1, 1]}
    )


@pytest.mark.parametrize(
    ("key", "value", "says"),
    [
        ("controller.adaptation", "leaky", "sigma"),
        ("controller.robust", "sat", "capped-slope"),
        ("controller.slope_max", 0.0, "slope_max"),
        ("controller.prior_bound", [1.0], "prior_bound"),
        ("controller.compensation_filter", -0.1, "compensation_filter"),
        ("controller.dead_zone", [0.01, -1.0], "dead_zone"),
    ],
)
def test_bad_options_are_refused_with_their_key(key, value, says):
    with pytest.raises(px.ScenarioError, match=says):
        px.load_scenario("paper-sine", set={key: value})


def test_options_are_selectable_per_follower():
    scn = px.load_scenario(
        "paper-sine",
        set={
            "robots[4].controller": {"kind": "secure-hardened"},
            "robots[3].controller": {"adaptation": "dead-zone"},
        },
    )
    assert scn.controller_for(4).kind == "secure-hardened"
    assert scn.controller_for(3).adaptation == "dead-zone"
    assert scn.controller_for(1).adaptation == "sigma"
    built = px.build(scn)  # followers with different laws are different engine groups
    kinds = sorted(type(g.controller.adaptation).__name__ for g in built.loop.controllers)
    assert kinds == ["DeadZone", "Projection", "SigmaModification"]


@pytest.mark.slow
def test_secure_hardened_meets_its_targets_on_paper_sine():
    """docs/findings.md section 4, on the nominal paper-sine (the Monte Carlo is a sweep): no
    limit cycle, RMS e1 at most 1.1x the paper controller's, a_hat within 1.5x the true bound
    over the last quarter, and the paper's bounds (RMS < 0.03, max < 0.06) still hold."""
    cmp = px.compare(
        px.load_scenario("paper-sine", set={"sim.t_final": 40.0}),
        controllers=["secure", "secure-hardened"],
    )
    runs = {name: px.metrics(ds) for name, ds in cmp.results.items()}
    paper, hard = runs["secure"], runs["secure-hardened"]
    assert paper.hf_tau.loc[4] > 0.3  # the paper's follower 4 is in its limit cycle ...
    assert (hard.hf_tau < 0.05).all()  # ... and no hardened follower is
    assert hard.rms_e1.mean() <= 1.1 * paper.rms_e1.mean()
    assert (hard.a_hat_v_ratio_end <= 1.5).all() and (hard.a_hat_w_ratio_end <= 1.5).all()
    assert (hard[["rms_e1", "rms_e2"]] < 0.03).all().all()
    assert (hard[["max_e1", "max_e2"]] < 0.06).all().all()


def test_the_compensation_filter_is_a_time_scale_of_the_run():
    """Its time constant is checked like the DSC filter's: a fixed step must be stable on it,
    and an adaptive run that would need hours of steps is refused before it starts."""
    with pytest.raises(px.ScenarioError, match=r"sim.dt.*compensation_filter \(0.001 s\)"):
        px.load_scenario(
            "paper-sine",
            set={"sim.solver": "rk4", "sim.dt": 0.005, "controller.compensation_filter": 0.001},
        )
    scn = px.load_scenario("paper-sine", set={"controller.compensation_filter": 1e-9})
    with pytest.raises(px.PhalanxError, match=r"controller.compensation_filter: the filter time"):
        px.build(scn)
