"""What the found attack is measured against, each under the same budget and scored by the
same objective: (a) the best sinusoid from a grid over frequency (log-spaced, 0.02-5 Hz by
default) and phase, (b) random search in the synthesis' own parameterisation with as many
simulations as the synthesis evaluated, (c) the scenario's own attack."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

from .._signals import Signal, Sinusoid
from ._problem import AttackProblem
from ._rollout import first_failure

PAIRED_PHASE = {"v": 0.0, "theta": 0.0, "omega": math.pi / 2}
"""The sinusoid's phase offset per field: omega a quarter period ahead of v, as the paper's
sine/cosine pair (eq. 5 in Section 4)."""


@dataclasses.dataclass(frozen=True)
class Baseline:
    name: str
    value: float | None  # the objective (None: the run broke)
    broke_at: float | None
    detail: str  # e.g. the best sinusoid's frequency and phase
    values: np.ndarray  # every candidate's objective (nan where the run broke)
    frequency: float = math.nan  # the best sinusoid's [Hz]
    phase: float = math.nan  # [rad]


def sinusoid_amplitudes(problem: AttackProblem) -> list[float]:
    """Per channel: a_max, or the level of an energy budget shared evenly (A^2 W / 2 each),
    whichever is smaller."""
    b, reach = problem.budget, problem.reach
    share = None
    if b.energy is not None:
        share = math.sqrt(2.0 * b.energy * (1.0 - 1e-3) / (len(reach.channels) * reach.duration))
    out = []
    for channel in reach.channels:
        a_max = b.amplitude[channel.field]
        levels = [x for x in (a_max, share) if x is not None]
        out.append(min(levels))
    return out


def sinusoid_signals(problem: AttackProblem, frequency: float, phase: float) -> tuple[Signal, ...]:
    reach = problem.reach
    return tuple(
        Sinusoid(
            a, frequency, phase=phase + PAIRED_PHASE[c.field], start=reach.t_start, end=reach.t_end
        )
        for a, c in zip(sinusoid_amplitudes(problem), reach.channels, strict=True)
    )


def _score(problem: AttackProblem, signals) -> tuple[float, float | None]:
    value, status, _ = problem.evaluate_signals(signals)
    broke = first_failure(status, problem.forward.ts)
    return (math.nan if broke is not None else value), broke


def _best(problem: AttackProblem, values: np.ndarray, broke: list) -> int:
    """Index of the most damaging candidate (a broken run beats any finite value)."""
    scores = np.where(np.isnan(values), -np.inf, problem.objective.sense * values)
    broken = [k for k, b in enumerate(broke) if b is not None]
    return broken[0] if broken else int(np.argmax(scores))


def best_sinusoid(
    problem: AttackProblem,
    frequencies: int = 12,
    phases: int = 4,
    f_range: tuple[float, float] = (0.02, 5.0),
    on_step: Callable[[], None] | None = None,
) -> Baseline:
    lo, hi = f_range
    if problem.budget.band is not None:
        hi = min(hi, problem.budget.band)
        lo = min(lo, hi)
    freqs = np.geomspace(lo, hi, frequencies) if frequencies > 1 else np.array([hi])
    phis = 2 * np.pi * np.arange(phases) / phases
    values = np.full((frequencies, phases), np.nan)
    broke: list = []
    for i, f in enumerate(freqs):
        for j, phi in enumerate(phis):
            values[i, j], b = _score(problem, sinusoid_signals(problem, float(f), float(phi)))
            broke.append(b)
            if on_step is not None:
                on_step()
    k = _best(problem, values.ravel(), broke)
    i, j = divmod(k, phases)
    v = values[i, j]
    return Baseline(
        "best sinusoid",
        None if np.isnan(v) else float(v),
        broke[k],
        f"{freqs[i]:.3g} Hz, phase {phis[j]:.3g} rad (grid {frequencies} x {phases}, "
        f"{lo:g}-{hi:g} Hz)",
        values,
        float(freqs[i]),
        float(phis[j]),
    )


def warm_start_from(problem: AttackProblem, sinusoid: Baseline) -> np.ndarray | None:
    """The z of the spline basis closest to the best sinusoid (None: another basis, or the
    sinusoid broke the formation, which no search can better)."""
    from ._basis import SplineBasis

    if not isinstance(problem.basis, SplineBasis) or sinusoid.value is None:
        return None
    signals = sinusoid_signals(problem, sinusoid.frequency, sinusoid.phase)
    return problem.basis.fit(signals, problem.reach, problem.budget)


def random_search(
    problem: AttackProblem,
    samples: int,
    seed: int = 0,
    scale: float = 1.0,
    on_step: Callable[[], None] | None = None,
) -> tuple[Baseline, np.ndarray]:
    """`samples` draws z ~ N(0, scale^2) in the synthesis' basis; (result, best z)."""
    rng = np.random.default_rng([seed, 7919])
    values, broke, zs = np.full(samples, np.nan), [], []
    for k in range(samples):
        z = problem.basis.initial(rng, problem.reach, scale)
        zs.append(z)
        values[k], b = _score(problem, problem.signals(jnp.asarray(z)))
        broke.append(b)
        if on_step is not None:
            on_step()
    k = _best(problem, values, broke)
    v = values[k]
    detail = f"best of {samples} draws of z ~ N(0, {scale:g}^2) in the {problem.basis.name} basis"
    return Baseline(
        "random search", None if np.isnan(v) else float(v), broke[k], detail, values
    ), zs[k]
