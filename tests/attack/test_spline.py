"""The `spline` signal kind (phalanx/_signals.CubicBSpline): the uniform cubic B-spline of
scipy's independent implementation, twice continuously differentiable across its knots, and
within gain x bound once squashed, whatever its values."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import BSpline

import phalanx as px
from phalanx._signals import CubicBSpline

jax.config.update("jax_enable_x64", True)

values_st = st.lists(st.floats(-50, 50, allow_nan=False), min_size=4, max_size=30)


def _scipy(values, h, start):
    n = len(values)
    knots = start + h * (np.arange(n + 4) - 3.0)  # uniform: spline covers [start, start+(n-3)h]
    return BSpline(knots, np.asarray(values), 3, extrapolate=False)


@settings(max_examples=40, deadline=None)
@given(values=values_st, h=st.floats(0.05, 2.0), start=st.floats(-5.0, 5.0))
def test_equals_scipy_bspline(values, h, start):
    n = len(values)
    end = start + (n - 3) * h
    sig = CubicBSpline(values, h, start, end)
    t = np.linspace(start, end, 97)[:-1]
    ours = np.asarray(jax.vmap(sig)(jnp.asarray(t)))
    np.testing.assert_allclose(ours, _scipy(values, h, start)(t), rtol=1e-12, atol=1e-10)


def test_twice_continuously_differentiable_across_knots():
    rng = np.random.default_rng(1)
    sig = CubicBSpline(rng.normal(size=12), 0.5, 0.0, 4.5)
    d1, d2 = jax.grad(sig.raw), jax.grad(jax.grad(sig.raw))
    for knot in 0.5 * np.arange(1, 9):
        lo, hi = jnp.asarray(np.nextafter(knot, -np.inf)), jnp.asarray(knot)
        for f in (sig.raw, d1, d2):
            assert float(f(lo)) == pytest.approx(float(f(hi)), abs=1e-9)
    assert len(sig.breakpoints()) == 0  # knots are not discontinuities for the solver


@settings(max_examples=40, deadline=None)
@given(values=values_st, bound=st.floats(0.01, 10.0), gain=st.floats(0.0, 1.0))
def test_squashed_spline_stays_within_gain_times_bound(values, bound, gain):
    n = len(values)
    sig = CubicBSpline(np.asarray(values) * 1e3, 0.1, 0.0, (n - 3) * 0.1, bound=bound, gain=gain)
    t = jnp.linspace(-0.05, (n - 3) * 0.1 + 0.05, 2001)
    a = np.asarray(jax.vmap(sig)(t))
    assert np.all(np.abs(a) <= gain * bound * (1 + 1e-12))


def test_saturated_spline_approaches_a_square_wave():
    """Large control points of alternating sign: |a| within 1 % of the bound away from the
    sign changes (the bang-bang limit the basis must be able to reach)."""
    values = np.repeat([40.0, -40.0, 40.0, -40.0], 6)
    sig = CubicBSpline(values, 0.25, 0.0, (len(values) - 3) * 0.25, bound=1.0)
    t = np.linspace(0.0, (len(values) - 3) * 0.25, 4001)[:-1]
    a = np.abs(np.asarray(jax.vmap(sig)(jnp.asarray(t))))
    assert np.mean(a > 0.99) > 0.85


def test_scenario_kind_builds_and_replays_the_same_signal():
    table = {"kind": "spline", "knot_spacing": 0.5, "values": [0.0, 1.0, -1.0, 2.0, 0.5],
             "start": 1.0, "bound": 1.5, "gain": 0.8}  # fmt: skip
    scn = px.load_scenario("paper-sine").replace(
        {"attacks": [{"transmitter": 0, "field": "v", "signal": table}], "sim.t_final": 1.0}
    )
    again = (
        px.load_scenario("paper-sine")
        .replace({"sim.t_final": 1.0})
        .replace({"attacks": [{"transmitter": 0, "field": "v", "signal": table}]})
    )
    built = px.build(scn)
    sig = built.loop.attacks.entries[0].signal
    assert isinstance(sig, CubicBSpline)
    assert float(sig.end) == pytest.approx(1.0 + 2 * 0.5)  # end defaults to what is covered
    with jax.enable_x64(True):
        t = jnp.asarray(1.7)
        ref = 0.8 * 1.5 * math.tanh(float(sig.raw(t)) / 1.5)
        assert float(sig(t)) == pytest.approx(ref, rel=1e-14)
    assert scn.to_toml() == again.to_toml()


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        ({"values": [1.0, 2.0, 3.0]}, "at least 4"),
        ({"end": 5.0}, "beyond what 5 values cover"),
        ({"gain": 1.5}, "less than or equal to 1"),
        ({"knot_spacing": 0.0}, "knot_spacing"),
    ],
)
def test_bad_spline_tables_are_refused_with_their_key(change, fragment):
    table = {"kind": "spline", "knot_spacing": 0.5, "values": [0.0, 1.0, -1.0, 2.0, 0.5],
             "start": 1.0, **change}  # fmt: skip
    with pytest.raises(px.ScenarioError) as info:
        px.load_scenario("paper-sine").replace(
            {"attacks": [{"transmitter": 0, "field": "v", "signal": table}]}
        )
    assert "attacks[0].signal" in str(info.value)
    assert fragment in str(info.value)


def test_fit_warm_starts_close_to_a_target_attack():
    """SplineBasis.fit: the z whose squashed spline follows a sinusoid (the warm start from the
    best sinusoid of the grid) to within a few per cent of the bound."""
    from phalanx._signals import Sinusoid
    from phalanx.attack._basis import SplineBasis
    from phalanx.attack._budget import parse_budget
    from phalanx.attack._reach import make_reach

    scn = px.load_scenario("paper-sine", set={"sim.t_final": 10.0})
    budget = parse_budget("v=1.0,omega=0.5")
    reach = make_reach(scn, budget.fields, window=(0.0, 10.0))
    basis = SplineBasis(0.25)
    targets = tuple(
        Sinusoid(0.9 * budget.amplitude[c.field], 0.3, phase=1.0, start=0.0, end=10.0)
        for c in reach.channels
    )
    with jax.enable_x64(True):
        z = basis.fit(targets, reach, budget)
        fitted = basis.signals(jnp.asarray(z), reach, budget)
        t = jnp.linspace(0.0, 10.0, 2001)[:-1]
        for got, want, c in zip(fitted, targets, reach.channels, strict=True):
            err = np.max(np.abs(np.asarray(jax.vmap(got)(t)) - np.asarray(jax.vmap(want)(t))))
            assert err <= 0.03 * budget.amplitude[c.field]
