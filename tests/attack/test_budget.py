"""Every parameter vector z gives an admissible attack: the amplitude bound at every sample
(and on a 10x finer grid), the energy budget, the band limit; hypothesis tries to break each
with wild parameters. And bad budgets and reaches are refused with a clear message."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import phalanx as px
from phalanx.attack._basis import ENERGY_MARGIN, FourierBasis, SplineBasis
from phalanx.attack._budget import Budget, parse_budget
from phalanx.attack._reach import make_reach

jax.config.update("jax_enable_x64", True)

SCN = px.load_scenario("paper-sine", set={"sim.t_final": 6.0})
FINE = 10 * 100  # samples per second: 10x the scenario's output rate


def _values(signals, t0, t1, rate=FINE):
    t = jnp.linspace(t0, t1, int((t1 - t0) * rate) + 1)[:-1]
    return np.stack([np.asarray(jax.vmap(s)(t)) for s in signals]), np.asarray(t)


def _energy(a, t):
    dt = t[1] - t[0]
    return float(np.sum(np.trapezoid(a * a, dx=dt, axis=1)))


scale_st = st.sampled_from([0.01, 1.0, 30.0, 1e4])


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31), scale=scale_st, a_v=st.floats(0.05, 3.0))
def test_spline_amplitude_bound_holds_everywhere(seed, scale, a_v):
    budget = parse_budget({"v": a_v, "omega": 0.5})
    reach = make_reach(SCN, budget.fields, window=(1.0, 5.0))
    basis = SplineBasis(0.3)
    z = np.random.default_rng(seed).normal(0.0, scale, (len(reach.channels), basis.n_params(reach)))
    signals = basis.signals(jnp.asarray(z), reach, budget)
    a, _ = _values(signals, 0.0, 6.0)
    for row, channel in zip(a, reach.channels, strict=True):
        assert np.max(np.abs(row)) <= budget.amplitude[channel.field] * (1 + 1e-12)
    outside, _ = _values(signals, 5.0, 6.0)
    assert np.all(outside == 0.0)  # nothing outside the window


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31), scale=scale_st, energy=st.floats(0.01, 20.0),
       bounded=st.booleans(), fourier=st.booleans())  # fmt: skip
def test_energy_budget_holds_on_a_fine_grid(seed, scale, energy, bounded, fourier):
    budget = Budget({"v": 1.0 if bounded else None, "omega": None}, energy=energy,
                    band=2.0 if fourier else None)  # fmt: skip
    reach = make_reach(SCN, budget.fields)
    basis = FourierBasis(2.0) if fourier else SplineBasis(0.2)
    z = basis.initial(np.random.default_rng(seed), reach, scale)
    signals = basis.signals(jnp.asarray(z), reach, budget)
    a, t = _values(signals, 0.0, 6.0, rate=4000)
    spent = _energy(a, t)
    assert spent <= energy * (1 + 1e-6)
    if scale >= 30.0:  # a large attack is scaled down onto the budget, not far below it
        assert spent >= energy * (1 - ENERGY_MARGIN) * (1 - 1e-3)


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**31), scale=scale_st, band=st.floats(0.3, 3.0))
def test_fourier_basis_is_band_limited_and_bounded(seed, scale, band):
    budget = parse_budget("v=0.7,omega=1.0", band=band)
    reach = make_reach(SCN, budget.fields, window=(0.0, 6.0))
    basis = FourierBasis(band)
    assert np.all(basis.frequencies(reach) <= band + 1e-12)
    z = basis.initial(np.random.default_rng(seed), reach, scale)
    signals = basis.signals(jnp.asarray(z), reach, budget)
    a, t = _values(signals, 0.0, 6.0, rate=200)
    for row, channel in zip(a, reach.channels, strict=True):
        assert np.max(np.abs(row)) <= budget.amplitude[channel.field] * (1 + 1e-12)
        power = np.abs(np.fft.rfft(row)) ** 2
        freqs = np.fft.rfftfreq(len(row), d=t[1] - t[0])
        # the window holds whole periods of every harmonic: no leakage above the band
        assert power[freqs > band + 1e-9].sum() <= 1e-18 * max(power.sum(), 1e-300)


def test_band_limit_with_the_spline_basis_is_refused():
    with pytest.raises(px.AttackError, match="Fourier basis"):
        SplineBasis(0.25).check(parse_budget("v=1", band=1.0))


@pytest.mark.parametrize(
    ("text", "kw", "fragment"),
    [
        ("", {}, "name at least one field"),
        ("v=abc", {}, "is not `field=bound`"),
        ("speed=1", {}, "unknown field 'speed'"),
        ("v=-1", {}, "must be positive"),
        ("v", {}, "no amplitude bound and there is no energy budget"),
        ("v=1", {"energy": math.nan}, "energy = nan must be positive"),
    ],
)
def test_bad_budgets_are_refused(text, kw, fragment):
    with pytest.raises(px.AttackError, match="budget") as info:
        parse_budget(text, **kw)
    assert fragment in str(info.value)


@pytest.mark.parametrize(
    ("links", "window", "fragment"),
    [
        ("0,9->4", None, "no link 9 -> 4"),
        ("4", None, "robot 4 transmits to no follower"),
        ("0,a", None, "'a' is not a transmitter"),
        (None, (5.0, 2.0), "0 <= start < end <= sim.t_final"),
        (None, (0.0, 99.0), "0 <= start < end <= sim.t_final"),
    ],
)
def test_bad_reaches_are_refused(links, window, fragment):
    with pytest.raises(px.AttackError) as info:
        make_reach(SCN, ("v",), links, window)
    assert fragment in str(info.value)


def test_default_reach_is_the_scenarios_attacked_links():
    reach = make_reach(SCN, ("v", "omega"))
    assert [c.label for c in reach.channels] == [
        "0->* v", "0->* omega", "1->* v", "1->* omega", "2->* v", "2->* omega",
    ]  # fmt: skip
    reach = make_reach(SCN, ("v",), "0,2->4")
    assert [c.label for c in reach.channels] == ["0->* v", "2->4 v"]
