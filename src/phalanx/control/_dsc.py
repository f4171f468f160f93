"""Dynamic surface control's first-order filter (below eq. 11).

    Gamma alpha_f' + alpha_f = alpha,   alpha_f(0) = alpha(0)

It replaces the time derivative of the virtual control alpha, which contains the unknown attack
signals and so cannot be computed, by the filtered signal's rate (alpha - alpha_f)/Gamma
(Remark 2).
"""

from __future__ import annotations

from jax import Array


def filter_rate(alpha_f: Array, alpha: Array, time_constant: Array) -> Array:
    """alpha_f' = (alpha - alpha_f) / Gamma (Gamma diagonal, given by its diagonal)."""
    return (alpha - alpha_f) / time_constant
