"""Dynamic surface control's first-order filter (below eq. 11).

    Gamma alpha_f' + alpha_f = alpha,   alpha_f(0) = alpha(0)

It replaces the time derivative of the virtual control alpha, which contains the unknown attack
signals and so cannot be computed, by the filtered signal's rate (alpha - alpha_f)/Gamma
(Remark 2).
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array


def filter_rate(alpha_f: Array, alpha: Array, time_constant: Array) -> Array:
    """alpha_f' = (alpha - alpha_f) / Gamma (Gamma diagonal, given by its diagonal)."""
    return (alpha - alpha_f) / time_constant


def filter_step(x: Array, rate: Array, time_constant: Array, period: float | Array) -> Array:
    """x one sampling period h later under x' = rate = (target - x)/T with the target held
    (sampled-data control): x + (target - x)(1 - exp(-h/T)) = x + h rate (1 - exp(-z))/z,
    z = h/T, the exact solution; forward Euler would take x + h rate (unstable for h > 2T)."""
    z = period / time_constant
    return x + period * rate * (-jnp.expm1(-z) / z)
