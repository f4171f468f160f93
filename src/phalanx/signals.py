"""Scalar signals of time: the building blocks of attacks, disturbances, leader commands and
time-varying formation references.

Every signal is an immutable pytree (its numbers are leaves, so a batch of scenarios that differ
only in amplitudes or phases is a stacked pytree that `jax.vmap` maps over) and is active on the
window [start, end). `discontinuities()` lists the times at which the signal or one of its
derivatives may jump, so that the adaptive solver can be told never to step over them.
"""

from __future__ import annotations

import abc
import math

import equinox as eqx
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
