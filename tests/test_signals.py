"""Scalar signals of time (phalanx.signals): windows, pulses, sums, discontinuities, pytrees."""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phalanx._signals import Constant, Pulses, SignalSum, Sinusoid

# one compiled evaluator for any signal of a given structure: t is traced, not baked in
evaluate = eqx.filter_jit(lambda signal, t: signal(t))


def value(signal, t: float) -> float:
    return float(evaluate(signal, jnp.asarray(t, dtype=jnp.float64)))


# ----------------------------------------------------------------------------------- windows


def test_constant_window_is_half_open():
    c = Constant(2.5, start=1.0, end=3.0)
    assert value(c, np.nextafter(1.0, -np.inf)) == 0.0
    assert value(c, 1.0) == 2.5  # start inclusive
    assert value(c, 2.0) == 2.5
    assert value(c, np.nextafter(3.0, -np.inf)) == 2.5
    assert value(c, 3.0) == 0.0  # end exclusive
    assert value(c, 10.0) == 0.0
    assert value(c, -5.0) == 0.0


def test_constant_default_window_is_everywhere():
    c = Constant(-1.25)
    for t in (-1e6, 0.0, 1e-300, 7.0, 1e6):
        assert value(c, t) == -1.25


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-3.0, 3.0),
    st.floats(0.05, 5.0),
    st.floats(-math.pi, math.pi),
    st.floats(-2.0, 2.0),
    st.floats(0.0, 20.0),
)
def test_sinusoid_inside_and_outside_its_window(amplitude, frequency, phase, offset, t):
    s = Sinusoid(amplitude, frequency, phase=phase, offset=offset, start=4.0, end=12.0)
    inside = 4.0 <= t < 12.0
    expected = offset + amplitude * math.sin(2 * math.pi * frequency * t + phase) if inside else 0
    assert value(s, t) == pytest.approx(expected, abs=1e-12)


def test_sinusoid_window_edges_and_frequency_in_hz():
    s = Sinusoid(2.0, 0.25, phase=0.0, offset=1.0, start=1.0, end=5.0)  # period 4 s
    assert value(s, 1.0) == pytest.approx(3.0, abs=1e-15)  # sin(pi/2) at the start, inclusive
    assert value(s, 3.0) == pytest.approx(-1.0, abs=1e-15)  # sin(3 pi/2)
    assert value(s, np.nextafter(5.0, -np.inf)) == pytest.approx(3.0, abs=1e-12)  # sin(5 pi/2)
    assert value(s, 5.0) == 0.0  # end exclusive
    assert value(s, 0.5) == 0.0


# ------------------------------------------------------------------------------------ pulses

PULSES = Pulses(times=[1.0, 1.5, 5.0], values=[2.0, 3.0, -1.0], width=1.0)


@pytest.mark.parametrize(
    ("t", "expected"),
    [
        (0.999, 0.0),
        (1.0, 2.0),  # rising edge inclusive
        (1.2, 2.0),
        (1.5, 5.0),  # second pulse starts: overlap sums
        (1.9, 5.0),
        (2.0, 3.0),  # first pulse ends (exclusive), second still on
        (2.499, 3.0),
        (2.5, 0.0),  # second pulse ends
        (4.999, 0.0),
        (5.0, -1.0),
        (5.999, -1.0),
        (6.0, 0.0),
        (100.0, 0.0),
    ],
)
def test_pulses_edges_and_overlap(t, expected):
    assert value(PULSES, t) == expected


def test_pulses_clipped_by_the_window():
    p = Pulses(times=[1.0, 1.5, 5.0], values=[2.0, 3.0, -1.0], width=1.0, start=1.2, end=5.5)
    assert value(p, 1.1) == 0.0  # pulse on, window not yet
    assert value(p, 1.2) == 2.0
    assert value(p, 1.6) == 5.0
    assert value(p, 5.4) == -1.0
    assert value(p, 5.5) == 0.0  # window closed while the pulse would still be on
    assert value(p, 5.7) == 0.0


# ------------------------------------------------------------------------------ sums, breaks


def test_signal_sum_adds_terms():
    total = SignalSum((Constant(1.0, start=0.0, end=2.0), PULSES, Sinusoid(1.0, 0.5, end=3.0)))
    for t in (0.5, 1.6, 2.2, 3.0, 5.5):
        expected = (
            (1.0 if 0.0 <= t < 2.0 else 0.0)
            + value(PULSES, t)
            + (math.sin(math.pi * t) if t < 3.0 else 0.0)
        )
        assert value(total, t) == pytest.approx(expected, abs=1e-14)


def test_empty_signal_sum_is_zero():
    empty = SignalSum(())
    assert value(empty, 3.0) == 0.0
    assert empty.discontinuities().size == 0


def test_discontinuities_are_finite_positive_window_and_pulse_edges():
    assert Constant(1.0).discontinuities().size == 0  # window (-inf, inf): no edge
    assert Constant(1.0, start=0.0).discontinuities().size == 0  # t = 0 is not a jump
    np.testing.assert_array_equal(Constant(1.0, start=2.0, end=7.0).discontinuities(), [2, 7])
    np.testing.assert_array_equal(Sinusoid(1.0, 1.0, start=3.0).discontinuities(), [3.0])
    np.testing.assert_array_equal(Sinusoid(1.0, 1.0, end=4.5).discontinuities(), [4.5])
    np.testing.assert_array_equal(PULSES.discontinuities(), [1.0, 1.5, 2.0, 2.5, 5.0, 6.0])
    p = Pulses(times=[0.0, 3.0], values=[1.0, 1.0], width=0.5, start=0.0, end=10.0)
    np.testing.assert_array_equal(p.discontinuities(), [0.5, 3.0, 3.5, 10.0])
    total = SignalSum((PULSES, Constant(1.0, start=2.0, end=8.0), Sinusoid(1.0, 1.0)))
    np.testing.assert_array_equal(total.discontinuities(), [1.0, 1.5, 2.0, 2.5, 5.0, 6.0, 8.0])


# ------------------------------------------------------------------------------ pytree / vmap


def test_sinusoid_batch_is_a_vmappable_pytree():
    amplitudes = [0.5, 1.0, -2.0, 3.0]
    signals = [Sinusoid(a, 0.3, phase=0.2, offset=0.1, start=1.0, end=9.0) for a in amplitudes]
    batch = jax.tree.map(lambda *leaves: jnp.stack(leaves), *signals)
    assert batch.amplitude.shape == (4,)
    t = 2.7
    out = jax.vmap(lambda s: s(jnp.asarray(t)))(batch)
    expected = [0.1 + a * math.sin(2 * math.pi * 0.3 * t + 0.2) for a in amplitudes]
    np.testing.assert_allclose(np.asarray(out), expected, rtol=1e-14)
    # outside the window every member is zero
    np.testing.assert_array_equal(np.asarray(jax.vmap(lambda s: s(jnp.asarray(9.5)))(batch)), 0)
    # and the leaves are the numbers: a batch over the window start works too
    starts = jax.tree.map(
        lambda *leaves: jnp.stack(leaves),
        *[Sinusoid(1.0, 0.3, start=s) for s in (1.0, 3.0, 5.0)],
    )
    out = np.asarray(jax.vmap(lambda s: s(jnp.asarray(4.0)))(starts))
    assert out[0] != 0.0 and out[1] != 0.0 and out[2] == 0.0


def test_pulses_vmapped_over_time():
    ts = jnp.array([0.5, 1.0, 1.7, 2.0, 2.6, 5.2])
    out = jax.vmap(PULSES.__call__)(ts)
    np.testing.assert_array_equal(np.asarray(out), [0.0, 2.0, 5.0, 3.0, 0.0, -1.0])


# ------------------------------------------------------- step, ramp, pulse train, multisine
from phalanx._signals import MultiSine, PulseTrain, Ramp, SmoothStep, smoothstep  # noqa: E402
from phalanx.formation._reference import FormationReference, ReferenceChange  # noqa: E402


def test_ramp_is_zero_before_start_and_linear_after():
    r = Ramp(0.5, start=2.0, end=6.0)
    assert value(r, 1.9) == 0.0
    assert value(r, 2.0) == 0.0
    assert value(r, 4.0) == pytest.approx(1.0, abs=1e-15)
    assert value(r, 6.0) == 0.0  # end exclusive
    assert list(r.discontinuities()) == [2.0, 6.0]


def test_pulse_train_switches_exactly_at_its_reported_edges():
    p = PulseTrain(0.7, period=0.3, width=0.1, start=1.0, end=3.0)
    edges = p.discontinuities()
    rises = 1.0 + 0.3 * np.arange(7)
    np.testing.assert_array_equal(edges, np.unique(np.concatenate([rises, rises + 0.1, [3.0]])))
    for rise in rises:
        assert value(p, rise) == 0.7  # on from the rise (inclusive)
        assert value(p, np.nextafter(rise, -np.inf)) == 0.0
        assert value(p, rise + 0.1) == 0.0  # off from the fall
        assert value(p, np.nextafter(rise + 0.1, -np.inf)) == 0.7
    assert value(p, 0.99) == 0.0


def test_pulse_train_needs_a_finite_end():
    with pytest.raises(ValueError, match="finite end"):
        PulseTrain(1.0, 1.0, 0.1, 0.0, np.inf)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31), st.floats(0.0, 100.0))
def test_multisine_is_bounded_by_the_sum_of_its_amplitudes(seed, t):
    rng = np.random.default_rng(seed)
    a = rng.uniform(0.0, 1.0, 5)
    s = MultiSine(a, rng.uniform(0.0, 2.0, 5), rng.uniform(0.0, 6.3, 5))
    assert abs(value(s, t)) <= a.sum() + 1e-12


# ------------------------------------------------------------- smooth steps (transitions)
def test_smoothstep_holds_its_end_values_and_is_c2():
    assert float(smoothstep(-0.5)) == 0.0 and float(smoothstep(1.5)) == 1.0
    assert float(smoothstep(0.5)) == 0.5
    for x in (0.0, 1.0):  # first and second derivatives vanish at both ends
        assert float(jax.grad(smoothstep)(x)) == 0.0
        assert abs(float(jax.grad(jax.grad(smoothstep))(x))) < 1e-12
    assert float(jax.grad(smoothstep)(0.5)) == pytest.approx(1.875, abs=1e-14)  # 30/16


def test_smooth_step_keeps_its_final_value_after_end():
    step = SmoothStep(-0.5, start=30.0, rise_end=40.0)
    assert value(step, 29.0) == 0.0
    assert value(step, 35.0) == pytest.approx(-0.25, abs=1e-15)
    assert value(step, 40.0) == -0.5
    assert value(step, 1e6) == -0.5
    assert list(step.discontinuities()) == [30.0, 40.0]


@settings(max_examples=40, deadline=None)
@given(st.floats(-2.0, 2.0), st.floats(0.0, 20.0), st.floats(0.5, 10.0), st.floats(-5.0, 40.0))
def test_reference_derivative_is_the_analytic_derivative(delta, start, duration, t):
    """What the controller receives as psi_d' (jax.jvp) is delta p'(s)/T, p' = 30 s^2 (1-s)^2."""
    ref = FormationReference(
        l_d=jnp.array([3.0, 2.0]),
        psi_d=jnp.array([0.0, 0.25]),
        changes=(ReferenceChange(1, 1, SmoothStep(delta, start, start + duration)),),
    )
    val, der = reference_at(ref, t)
    s = min(max((t - start) / duration, 0.0), 1.0)
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    assert float(val[1, 1]) == pytest.approx(0.25 + delta * blend, abs=1e-13)
    assert float(der[1, 1]) == pytest.approx(delta * 30 * s**2 * (1 - s) ** 2 / duration, abs=1e-12)
    assert float(der[0, 0]) == 0.0 and float(der[1, 0]) == 0.0 and float(val[0, 0]) == 3.0


reference_at = eqx.filter_jit(lambda ref, t: ref(jnp.asarray(t, dtype=jnp.float64)))
