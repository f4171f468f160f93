"""Options of the secure controller's attack compensation (docs/hardening.md): how the
attack-bound estimates a_hat adapt, and the robust term they drive.

The paper's choices are the defaults and compute exactly what eq. (18) and the tanh terms of
zeta (below eq. 16) print:

    a_hat' = gamma (y - sigma a_hat),   y = (|e1| + |e2|/l, |e2|)          (18)
    a tanh(a e / eps)                                                     (zeta1, zeta2)

The variants answer what docs/findings.md found: a_hat is a leaky integral of the residual
errors, so it settles at y/sigma (5-8x the true bound), and the slope a_hat^2/eps of the robust
term then outruns the torque loop. Each class is final; the law is chosen by its class, so
followers with different laws are different engine structures (evaluated in separate groups).
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp
from jax import Array


class AdaptationLaw(eqx.Module):
    """a_hat' for both channels (v, omega), shapes (2,)."""

    @abc.abstractmethod
    def rate(self, a_hat: Array, drive: Array, gamma: Array, sigma: Array) -> Array:
        """d a_hat / dt from the estimates, the drive y of eq. (18), the rates gamma and the
        paper's leaks sigma (sigma_1, sigma_2)."""


class SigmaModification(AdaptationLaw):
    """Eq. (18) as printed: a leak sigma towards 0 (Ioannou and Kokotovic's sigma-modification)."""

    def rate(self, a_hat, drive, gamma, sigma):
        return gamma * drive - gamma * sigma * a_hat


class SigmaToPrior(AdaptationLaw):
    """a_hat' = gamma (y - sigma (a_hat - a_0)): the leak pulls towards a prior bound a_0
    instead of 0. In the Lyapunov step the leak's residual sigma a_bar^2 / 2 becomes
    sigma (a_bar - a_0)^2 / 2, the smaller the better the prior; the equilibrium
    a_0 + y/sigma still integrates the residual errors."""

    prior: Array  # a_0, (2,) [m/s, rad/s]

    def rate(self, a_hat, drive, gamma, sigma):
        return gamma * (drive - sigma * (a_hat - self.prior))


class EModification(AdaptationLaw):
    """Narendra and Annaswamy's e-modification: the leak is scaled by the error,
    a_hat' = gamma y (1 - a_hat / a_0), so a_hat moves only while there is error and then
    towards a_0 (= 1/sigma_e); it does not drift while the errors are small, and does not
    integrate them up to y/sigma. Replaces the paper's sigma leak."""

    prior: Array  # a_0 = 1/sigma_e, (2,)

    def rate(self, a_hat, drive, gamma, sigma):
        return gamma * drive * (1.0 - a_hat / self.prior)


class Projection(AdaptationLaw):
    """Eq. (18) projected onto 0 <= a_hat <= a_max (the smooth projection operator of
    Lavretsky and Gibson, arXiv:1112.4232, for a scalar parameter): with
    f = ((1 + tol) a^2 - a_max^2) / (tol a_max^2), which is <= 0 up to a_max/sqrt(1 + tol) and
    1 at a_max, an increasing update is scaled by (1 - f) once f > 0, so a_hat never exceeds
    a_max; a decreasing one passes. a_hat >= 0 needs nothing: y >= 0 and the leak stops at 0.
    (a_hat - a_bar)(Proj(y) - y) <= 0 when a_bar <= a_max/sqrt(1 + tol) (the true bound inside
    the set where f <= 0), so the paper's V' only gets more negative; with a prior below the
    true bound the argument fails (docs/hardening.md)."""

    bound: Array  # a_max, (2,)
    tolerance: Array  # tol > 0: the width of the boundary layer, as a fraction

    def rate(self, a_hat, drive, gamma, sigma):
        y = gamma * drive - gamma * sigma * a_hat
        a_max2 = self.bound * self.bound
        f = ((1.0 + self.tolerance) * a_hat * a_hat - a_max2) / (self.tolerance * a_max2)
        return jnp.where((f > 0.0) & (y > 0.0), y * (1.0 - f), y)


class DeadZone(AdaptationLaw):
    """a_hat' = gamma (dz(y) - sigma a_hat) with the smooth dead zone
    dz(y) = y - delta tanh(y / delta): ~ y^3 / (3 delta^2) inside |y| < delta, y - delta
    beyond, so errors the loop already holds within delta no longer pump a_hat up (Ioannou and
    Sun, Robust Adaptive Control, sec. 8.5.4). The residual a~ (y - dz(y)) <= |a~| delta
    joins the ultimate bound."""

    width: Array  # delta, (2,) [m, rad]: the v channel's drive is in m, the omega channel's in rad

    def rate(self, a_hat, drive, gamma, sigma):
        # >= 0 as the exact value is (tanh rounded up can make a tiny drive 1e-30 negative)
        dz = jnp.maximum(drive - self.width * jnp.tanh(drive / self.width), 0.0)
        return gamma * dz - gamma * sigma * a_hat


class RobustTerm(eqx.Module):
    """The compensation a tanh(a e / eps) of zeta; `scale` = l for the term (a_v/l) tanh(a_v e2 /
    (eps l)) of zeta2."""

    @abc.abstractmethod
    def __call__(self, a: Array, e: Array, eps: Array, scale: Array | None = None) -> Array: ...


def _tanh_term(a, e, eps, scale):
    if scale is None:
        return a * jnp.tanh(a * e / eps)
    return (a / scale) * jnp.tanh(a * e / (eps * scale))


class PaperTanh(RobustTerm):
    """The paper's term: its slope at e = 0 is a^2/eps (a^2/(eps l^2) with scale l)."""

    def __call__(self, a, e, eps, scale=None):
        return _tanh_term(a, e, eps, scale)


class CappedSlope(RobustTerm):
    """The same term with eps_eff = eps + a^2/g_max: its slope a^2 g_max / (eps g_max + a^2)
    stays below g_max however large a grows (and is a^2/eps for small a), its amplitude is
    still a. Smooth in a and e (unlike max(eps, a^2/g_max)), so adaptive steps and gradients
    see no kink. Lemma 1 holds for any eps_eff > 0: the residual 3 kappa eps of (17) becomes
    3 kappa (eps + a_hat^2/g_max), bounded while a_hat is."""

    slope_max: Array  # g_max [1/s]

    def __call__(self, a, e, eps, scale=None):
        return _tanh_term(a, e, eps + a * a / self.slope_max, scale)
