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

import phalanx._jax  # noqa: F401  (float64 for JAX)
from phalanx.signals import Constant, Pulses, SignalSum, Sinusoid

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
