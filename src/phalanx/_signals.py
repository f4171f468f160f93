"""Scalar signals of time: the building blocks of attacks, disturbances, leader commands and
time-varying formation references, and `sum_into`, which places many of them in one array (the
attacks of every link, the disturbances of every wheel).

Every signal is an immutable pytree (its numbers are leaves, so a batch of scenarios that differ
only in amplitudes or phases is a stacked pytree that `jax.vmap` maps over) and is active on the
window [start, end). `discontinuities()` lists the times at which the signal or one of its
derivatives may jump, so that the adaptive solver can be told never to step over them.
"""

from __future__ import annotations

import abc
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

_f64 = jnp.float64


def _arr(x) -> Array:
    return jnp.asarray(x, dtype=_f64)


class Signal(eqx.Module):
    """A scalar function of time, zero outside [start, end)."""

    start: eqx.AbstractVar[Array]
    end: eqx.AbstractVar[Array]

    @abc.abstractmethod
    def active_value(self, t: Array) -> Array:
        """The value inside the window."""

    @abc.abstractmethod
    def breakpoints(self) -> list[float]:
        """Discontinuities inside the window (besides its edges)."""

    def __call__(self, t: Array) -> Array:
        inside = (t >= self.start) & (t < self.end)
        return jnp.where(inside, self.active_value(t), 0.0)

    def discontinuities(self) -> np.ndarray:
        edges = [float(self.start), float(self.end), *self.breakpoints()]
        return np.array(sorted({e for e in edges if math.isfinite(e) and e > 0.0}))

    def num_discontinuities(self, t_final: float) -> float:
        """At most how many discontinuities lie in (0, t_final], known without listing them
        (the pre-run cost estimate, sim/_cost.py, asks before any are listed)."""
        return float(len(self.discontinuities()))


class Constant(Signal):
    """value on [start, end)."""

    value: Array
    start: Array
    end: Array

    def __init__(self, value, start=-np.inf, end=np.inf):
        self.value, self.start, self.end = _arr(value), _arr(start), _arr(end)

    def active_value(self, t):
        return self.value + 0.0 * t

    def breakpoints(self):
        return []


class Sinusoid(Signal):
    """offset + amplitude * sin(2 pi frequency t + phase) on [start, end); frequency in Hz."""

    amplitude: Array
    frequency: Array
    phase: Array
    offset: Array
    start: Array
    end: Array

    def __init__(self, amplitude, frequency, phase=0.0, offset=0.0, start=-np.inf, end=np.inf):
        self.amplitude, self.frequency = _arr(amplitude), _arr(frequency)
        self.phase, self.offset = _arr(phase), _arr(offset)
        self.start, self.end = _arr(start), _arr(end)

    def active_value(self, t):
        return self.offset + self.amplitude * jnp.sin(
            2.0 * jnp.pi * self.frequency * t + self.phase
        )

    def breakpoints(self):
        return []


class Pulses(Signal):
    """Rectangular pulses: values[k] on [times[k], times[k] + width), summed where they overlap."""

    times: Array
    values: Array
    width: Array
    start: Array
    end: Array

    def __init__(self, times, values, width, start=-np.inf, end=np.inf):
        self.times, self.values, self.width = _arr(times), _arr(values), _arr(width)
        self.start, self.end = _arr(start), _arr(end)

    def active_value(self, t):
        on = (t >= self.times) & (t < self.times + self.width)
        return jnp.sum(jnp.where(on, self.values, 0.0))

    def breakpoints(self):
        times = np.asarray(self.times)
        return [*times.tolist(), *(times + float(self.width)).tolist()]


class Ramp(Signal):
    """slope * (t - start) on [start, end)."""

    slope: Array
    start: Array
    end: Array

    def __init__(self, slope, start, end=np.inf):
        self.slope, self.start, self.end = _arr(slope), _arr(start), _arr(end)

    def active_value(self, t):
        return self.slope * (t - self.start)

    def breakpoints(self):
        return []  # the kink at start is a window edge


class PulseTrain(Signal):
    """amplitude on [start + k period, start + k period + width), k = 0, 1, ..., inside
    [start, end). `end` must be finite: every pulse edge is a discontinuity to report (the
    builder passes min(end, t_final + period) for an endless train)."""

    amplitude: Array
    period: Array
    width: Array
    start: Array
    end: Array

    def __init__(self, amplitude, period, width, start, end):
        if not math.isfinite(float(end)):
            raise ValueError("a pulse train needs a finite end (its edges are discontinuities)")
        self.amplitude, self.period, self.width = _arr(amplitude), _arr(period), _arr(width)
        self.start, self.end = _arr(start), _arr(end)

    def active_value(self, t):
        # the pulse k with start + period k <= t, its rise computed exactly as breakpoints() does
        # (not with a float modulo), so the value switches precisely at the reported edges
        k = jnp.floor((t - self.start) / self.period)
        k = jnp.where(t < self.start + self.period * k, k - 1.0, k)
        k = jnp.where(t >= self.start + self.period * (k + 1.0), k + 1.0, k)
        rise = self.start + self.period * k
        return jnp.where(t < rise + self.width, self.amplitude, 0.0)

    def breakpoints(self):
        """The rises and falls from the last rise before t = 0 on (earlier ones cannot be
        crossed by a run), each computed as active_value does: start + period * k."""
        start, end = float(self.start), float(self.end)
        period, width = float(self.period), float(self.width)
        first = max(0, math.floor(-start / period)) if start < 0.0 else 0
        rises = start + period * np.arange(first, math.ceil((end - start) / period))
        return [*rises.tolist(), *(rises + width).tolist()]

    def num_discontinuities(self, t_final: float) -> float:
        low, high = max(float(self.start), 0.0), min(float(self.end), t_final)
        if not high > low:
            return 2.0
        return 2.0 * math.ceil((high - low) / float(self.period)) + 4.0


class MultiSine(Signal):
    """sum_k amplitudes[k] sin(2 pi frequencies[k] t + phases[k]) on [start, end); Hz."""

    amplitudes: Array
    frequencies: Array
    phases: Array
    start: Array
    end: Array

    def __init__(self, amplitudes, frequencies, phases, start=-np.inf, end=np.inf):
        self.amplitudes, self.frequencies = _arr(amplitudes), _arr(frequencies)
        self.phases, self.start, self.end = _arr(phases), _arr(start), _arr(end)

    def active_value(self, t):
        arg = 2.0 * jnp.pi * self.frequencies * t + self.phases
        return jnp.sum(self.amplitudes * jnp.sin(arg))

    def breakpoints(self):
        return []


class CubicBSpline(Signal):
    """A uniform cubic B-spline through `values` (control points), knots every `knot_spacing`
    seconds from `start`, optionally squashed: gain * bound * tanh(s(t) / bound), so that
    |a(t)| < gain * bound at every t (what attack synthesis writes, attack/). With control
    points c_0 .. c_{n-1} it covers [start, start + (n - 3) knot_spacing]; on the segment
    u = (t - start) / h in [i, i + 1)

        s(t) = sum_{j=0..3} c_{i+j} b_j(u - i),   b = ((1-f)^3, 3f^3 - 6f^2 + 4,
                                                       -3f^3 + 3f^2 + 3f + 1, f^3) / 6,

    twice continuously differentiable across knots (so knots are not discontinuities). A large
    |s| saturates tanh: the squashed spline approaches a bang-bang signal."""

    values: Array
    knot_spacing: Array
    bound: Array  # inf: no squash
    gain: Array
    start: Array
    end: Array

    def __init__(self, values, knot_spacing, start, end, bound=np.inf, gain=1.0):
        values = _arr(values)
        if values.ndim != 1 or values.shape[0] < 4:
            raise ValueError("a cubic B-spline needs at least 4 control points")
        self.values, self.knot_spacing = values, _arr(knot_spacing)
        self.bound, self.gain = _arr(bound), _arr(gain)
        self.start, self.end = _arr(start), _arr(end)

    def raw(self, t: Array) -> Array:
        """s(t), the spline before the squash (extrapolated by the end segments outside)."""
        n = self.values.shape[0]
        u = (t - self.start) / self.knot_spacing
        i = jnp.clip(jnp.floor(u), 0, n - 4)
        f = u - i
        c = jax.lax.dynamic_slice(self.values, (i.astype(jnp.int32),), (4,))
        g = 1.0 - f
        f2 = f * f
        b = jnp.stack(
            [g * g * g, (3.0 * f - 6.0) * f2 + 4.0, ((-3.0 * f + 3.0) * f + 3.0) * f + 1.0, f2 * f]
        )
        return jnp.sum(c * b) / 6.0

    def active_value(self, t):
        s = self.raw(t)
        finite = jnp.isfinite(self.bound)
        bound = jnp.where(finite, self.bound, 1.0)  # no inf inside tanh: its gradient is NaN
        return self.gain * jnp.where(finite, bound * jnp.tanh(s / bound), s)

    def breakpoints(self):
        return []  # C2 across knots; the window edges are the only jumps


def smoothstep(s: Array) -> Array:
    """The quintic smoothstep 10 s^3 - 15 s^4 + 6 s^5 on [0, 1], held at 0 and 1 outside: the
    lowest-degree polynomial blend whose first and second derivatives vanish at both ends (C2)."""
    s = jnp.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


class SmoothStep(Signal):
    """A C2 transition: 0 before `start`, delta * smoothstep((t - start) / (rise_end - start))
    during the rise, and delta from `rise_end` on (the window is [start, inf), so the final value
    is held; it is not zeroed at rise_end). Value, first and second derivative are continuous;
    the third jumps at start and rise_end, which are reported as discontinuities so that the
    solver restarts there (harmless: a chunk boundary)."""

    delta: Array
    rise_end: Array
    start: Array
    end: Array

    def __init__(self, delta, start, rise_end):
        self.delta, self.start, self.rise_end = _arr(delta), _arr(start), _arr(rise_end)
        self.end = _arr(np.inf)

    def active_value(self, t):
        return self.delta * smoothstep((t - self.start) / (self.rise_end - self.start))

    def breakpoints(self):
        return [float(self.rise_end)]


class SignalSum(eqx.Module):
    """The sum of several signals (an empty sum is zero)."""

    terms: tuple[Signal, ...]

    def __call__(self, t: Array) -> Array:
        total = _arr(0.0) + 0.0 * t
        for term in self.terms:
            total = total + term(t)
        return total

    def discontinuities(self) -> np.ndarray:
        parts = [term.discontinuities() for term in self.terms]
        return np.unique(np.concatenate(parts)) if parts else np.zeros(0)


def sum_into(t: Array, signals, targets: list[tuple[int, int]], shape: tuple[int, int]) -> Array:
    """An array of `shape` whose entry targets[k] is the sum of signals[k](t) aimed at it.

    A multiply-and-sum with a constant 0/1 mask instead of one scatter per entry (or a matrix
    product): on XLA's CPU backend every scatter and every dot is a separate kernel, and this runs
    in the innermost loop, where a reduction fuses with its neighbours.
    """
    if not signals:
        return jnp.zeros(shape) + 0.0 * t
    values = jnp.stack([s(t) for s in signals])
    placement = np.zeros((len(signals), *shape))
    for k, (row, col) in enumerate(targets):
        placement[k, row, col] = 1.0
    return jnp.sum(values[:, None, None] * placement, axis=0)
