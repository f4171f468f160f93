"""Solvers beyond diffrax's built-ins.

Classical fourth-order Runge-Kutta, declared through diffrax's own Butcher-tableau machinery
(no hand-written stepping loop); its order is checked in tests/sim/test_solvers.py.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import diffrax
import numpy as np

_rk4_tableau = diffrax.ButcherTableau(
    c=np.array([0.5, 0.5, 1.0]),
    b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
    b_error=np.zeros(4),  # no embedded method: use with a fixed step only
    a_lower=(np.array([0.5]), np.array([0.0, 0.5]), np.array([0.0, 0.0, 1.0])),
)


class RK4(diffrax.AbstractERK):
    """The classical 4th-order Runge-Kutta method (fixed step; no error estimate)."""

    tableau: ClassVar[diffrax.ButcherTableau] = _rk4_tableau
    interpolation_cls: ClassVar[Callable[..., diffrax.ThirdOrderHermitePolynomialInterpolation]] = (
        diffrax.ThirdOrderHermitePolynomialInterpolation.from_k
    )

    def order(self, terms):
        del terms
        return 4


ADAPTIVE_SOLVERS: dict[str, Callable[[], diffrax.AbstractSolver]] = {
    "tsit5": diffrax.Tsit5,
    "dopri5": diffrax.Dopri5,
    "dopri8": diffrax.Dopri8,
}
FIXED_SOLVERS: dict[str, Callable[[], diffrax.AbstractSolver]] = {
    "rk4": RK4,
    "heun": diffrax.Heun,
    "euler": diffrax.Euler,
}
