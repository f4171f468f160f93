"""Attack signals of parameters z (one row per channel), with the budget built in, so that
every z gives an admissible attack and the optimiser needs no constraint:

- `SplineBasis`: a uniform cubic B-spline per channel, squashed by a_max tanh(. / a_max) for
  an amplitude bound. Smooth and local (a knot moves the signal near it only), and a large
  |z| saturates tanh, so the family approaches the square waves that Pontryagin's principle
  predicts for an amplitude-bounded optimum (bang-bang). Knot spacing 0.05-0.5 s resolves
  switching at that scale.
- `FourierBasis`: sum_k A_k sin(2 pi k t / W + phi_k) for k / W <= f_max, strictly band
  limited; an amplitude bound caps sum |A_k| <= a_max (a sufficient condition, so this family
  cannot approach a square wave: use the spline for the amplitude-bounded case).

An energy budget scales every channel by one gain g = min(1, sqrt(E / sum of energies)), the
energy computed by Gauss-Legendre quadrature (6 nodes per knot interval or per 1 / (8 f_max)
seconds) and aimed 0.1 % below E so that a finer check cannot find it above.

The signals are phalanx's own kinds (`spline`, `multisine`): the found attack is written to a
scenario file with exactly the numbers simulated, and `phalanx run` replays it bit for bit.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .._errors import AttackError
from .._signals import CubicBSpline, MultiSine, Signal
from ._budget import Budget
from ._reach import Reach

ENERGY_MARGIN = 1e-3  # aim this fraction below the energy budget (the quadrature's safety)
_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(6)


def quadrature_grid(t0: float, t1: float, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [t0, t1] cut into intervals of at most `width`."""
    n = max(1, math.ceil((t1 - t0) / width - 1e-9))
    edges = np.linspace(t0, t1, n + 1)
    half = np.diff(edges)[:, None] / 2.0
    nodes = (edges[:-1, None] + half) + half * _NODES[None, :]
    return nodes.ravel(), (half * _WEIGHTS[None, :]).ravel()


def energy(signal: Signal, nodes: np.ndarray, weights: np.ndarray) -> Array:
    """int a(t)^2 dt by the quadrature rule (nodes, weights)."""
    values = jax.vmap(signal)(jnp.asarray(nodes))
    return jnp.sum(jnp.asarray(weights) * values * values)


def energy_gain(energies: Array, budget: Budget) -> Array:
    """The common gain that brings the total energy to at most the budget (1 if within)."""
    if budget.energy is None:
        return jnp.asarray(1.0)
    target = budget.energy * (1.0 - ENERGY_MARGIN)
    total = jnp.sum(energies)
    return jnp.minimum(1.0, jnp.sqrt(target / jnp.maximum(total, 1e-300)))


def _reference_level(reach: Reach, budget: Budget, field: str) -> float:
    """The signal level z = 1 stands for: a_max, or the RMS level of an energy budget spread
    evenly over the channels."""
    a_max = budget.amplitude[field]
    if a_max is not None:
        return a_max
    assert budget.energy is not None  # Budget: unbounded fields need an energy budget
    return math.sqrt(budget.energy / (len(reach.channels) * reach.duration))


@dataclasses.dataclass(frozen=True)
class SplineBasis:
    knot_spacing: float = 0.05  # [s] requested; shortened so knots tile the window exactly

    name = "spline"

    def __post_init__(self):
        if not (math.isfinite(self.knot_spacing) and 1e-3 <= self.knot_spacing <= 1e3):
            raise AttackError(
                f"knot spacing {self.knot_spacing!r} s: expected 1e-3 to 1e3 s (0.05-0.5 s "
                "resolves the switching of a bang-bang attack)"
            )

    def check(self, budget: Budget) -> None:
        if budget.band is not None:
            raise AttackError("a band limit needs the Fourier basis (--basis fourier)")

    def layout(self, reach: Reach) -> tuple[float, int]:
        """(knot spacing, control points per channel)."""
        intervals = max(1, math.ceil(reach.duration / self.knot_spacing - 1e-9))
        return reach.duration / intervals, intervals + 3

    def n_params(self, reach: Reach) -> int:
        return self.layout(reach)[1]

    def initial(self, rng: np.random.Generator, reach: Reach, scale: float) -> np.ndarray:
        return rng.normal(0.0, scale, (len(reach.channels), self.n_params(reach)))

    def quadrature(self, reach: Reach) -> tuple[np.ndarray, np.ndarray]:
        return quadrature_grid(reach.t_start, reach.t_end, self.layout(reach)[0])

    def fit(self, signals: tuple[Signal, ...], reach: Reach, budget: Budget) -> np.ndarray:
        """The z whose attack is closest to `signals` (a warm start): least squares of the
        spline s on the target's pre-image a_max atanh(a / a_max), the target held to 95 % of
        the bound so that the pre-image stays finite."""
        from scipy.interpolate import BSpline

        h, n = self.layout(reach)
        t = np.linspace(reach.t_start, reach.t_end, 8 * (n - 3) + 1)[:-1]
        knots = reach.t_start + h * (np.arange(n + 4) - 3.0)
        design = BSpline.design_matrix(t, knots, 3).toarray()
        rows = []
        for sig, channel in zip(signals, reach.channels, strict=True):
            a = np.asarray(jax.vmap(sig)(jnp.asarray(t)))
            a_max = budget.amplitude[channel.field]
            level = _reference_level(reach, budget, channel.field)
            raw = a if a_max is None else a_max * np.arctanh(np.clip(a / a_max, -0.95, 0.95))
            rows.append(np.linalg.lstsq(design, raw / level, rcond=None)[0])
        return np.stack(rows)

    def signals(self, z: Array, reach: Reach, budget: Budget) -> tuple[Signal, ...]:
        h, _ = self.layout(reach)
        raw = []
        for row, channel in zip(z, reach.channels, strict=True):
            a_max = budget.amplitude[channel.field]
            level = _reference_level(reach, budget, channel.field)
            bound = math.inf if a_max is None else a_max
            raw.append(CubicBSpline(level * row, h, reach.t_start, reach.t_end, bound=bound))
        nodes, weights = self.quadrature(reach)
        gain = energy_gain(jnp.stack([energy(s, nodes, weights) for s in raw]), budget)
        return tuple(
            CubicBSpline(s.values, h, reach.t_start, reach.t_end, bound=s.bound, gain=gain)
            for s in raw
        )

    @staticmethod
    def table(signal: Signal) -> dict:
        assert isinstance(signal, CubicBSpline)
        table = {
            "kind": "spline",
            "knot_spacing": float(signal.knot_spacing),
            "start": float(signal.start),
            "end": float(signal.end),
            "gain": float(signal.gain),
            "values": [float(v) for v in np.asarray(signal.values)],
        }
        if math.isfinite(float(signal.bound)):
            table["bound"] = float(signal.bound)
        return table


@dataclasses.dataclass(frozen=True)
class FourierBasis:
    f_max: float  # [Hz]

    name = "fourier"

    def check(self, budget: Budget) -> None:
        if budget.band is not None and self.f_max > budget.band * (1 + 1e-12):
            raise AttackError(f"the Fourier basis reaches {self.f_max:g} Hz, above the band limit")

    def frequencies(self, reach: Reach) -> np.ndarray:
        """k / W for k = 0 .. floor(f_max W): the harmonics of the window (0: a bias)."""
        k_max = math.floor(self.f_max * reach.duration + 1e-9)
        if k_max < 1:
            raise AttackError(
                f"band {self.f_max:g} Hz holds no harmonic of the {reach.duration:g} s window "
                f"(the lowest is {1 / reach.duration:g} Hz)"
            )
        return np.arange(k_max + 1) / reach.duration

    def n_params(self, reach: Reach) -> int:
        return 2 * len(self.frequencies(reach))

    def initial(self, rng: np.random.Generator, reach: Reach, scale: float) -> np.ndarray:
        k = len(self.frequencies(reach))
        amplitudes = rng.normal(0.0, scale / math.sqrt(k), (len(reach.channels), k))
        phases = rng.uniform(0.0, 2 * math.pi, (len(reach.channels), k))
        return np.concatenate([amplitudes, phases], axis=1)

    def quadrature(self, reach: Reach) -> tuple[np.ndarray, np.ndarray]:
        return quadrature_grid(reach.t_start, reach.t_end, 1.0 / (8.0 * self.f_max))

    def signals(self, z: Array, reach: Reach, budget: Budget) -> tuple[Signal, ...]:
        freqs = self.frequencies(reach)
        k = len(freqs)
        raw = []
        for row, channel in zip(z, reach.channels, strict=True):
            a_max = budget.amplitude[channel.field]
            amplitudes = _reference_level(reach, budget, channel.field) * row[:k]
            if a_max is not None:  # sum |A_k| <= a_max bounds |a(t)| by a_max
                l1 = jnp.sum(jnp.abs(amplitudes))
                amplitudes = amplitudes * jnp.minimum(1.0, a_max / jnp.maximum(l1, 1e-300))
            # the window's phase origin: sin(2 pi f (t - t0) + phi) = sin(2 pi f t + phi')
            phases = row[k:] - 2 * jnp.pi * freqs * reach.t_start
            raw.append((amplitudes, phases))
        nodes, weights = self.quadrature(reach)
        unscaled = [MultiSine(a, freqs, p, reach.t_start, reach.t_end) for a, p in raw]
        gain = energy_gain(jnp.stack([energy(s, nodes, weights) for s in unscaled]), budget)
        return tuple(MultiSine(gain * a, freqs, p, reach.t_start, reach.t_end) for a, p in raw)

    @staticmethod
    def table(signal: Signal) -> dict:
        assert isinstance(signal, MultiSine)
        return {
            "kind": "multisine",
            "start": float(signal.start),
            "end": float(signal.end),
            "amplitudes": [float(v) for v in np.asarray(signal.amplitudes)],
            "frequencies": [float(v) for v in np.asarray(signal.frequencies)],
            "phases": [float(v) for v in np.asarray(signal.phases)],
        }


Basis = SplineBasis | FourierBasis
