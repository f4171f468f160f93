"""The safety filter's quadratic program, solved exactly: two unknowns, K half-planes.

    minimise ||u - u_nom||^2   subject to   g_k . u >= b_k  for the rows k with active[k]

A strictly convex QP in the plane has its minimiser where at most two constraints hold with
equality (a third one through the same point is implied by the other two or is redundant), so
the minimiser is one of 1 + K + K (K - 1) / 2 candidates: u_nom itself, its projection onto each
constraint's line, and each pair of lines' intersection. The feasible candidate of least cost is
the solution, exactly: no iteration, no tolerance but rounding, and under `jax.grad` the
derivative of the active set's closed form (the QP's own sensitivity where the active set does
not change). An empty feasible set gives the candidate of least worst violation, flagged.
tests/safety/test_qp.py checks it against OSQP on random instances.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

FEASIBLE = 1e-9  # a candidate may violate a row by this much, relative to the row's scale


class QPSolution(NamedTuple):
    u: Array  # (2,) the minimiser
    active: Array  # () how many rows hold with equality there (within FEASIBLE)
    infeasible: Array  # () bool: no point satisfies every row; u violates the fewest worst


def _pairs(k: int) -> tuple[np.ndarray, np.ndarray]:
    i, j = np.triu_indices(k, 1)
    return i, j


def _safe(den: Array) -> Array:
    return jnp.where(jnp.abs(den) > 0.0, den, 1.0)


def _norm(norm2: Array) -> Array:
    """sqrt with a finite derivative at 0 (an inactive row's g is zero)."""
    return jnp.where(norm2 > 0.0, jnp.sqrt(_safe(norm2)), 0.0)


def solve_planar_qp(u_nom: Array, g: Array, b: Array, active: Array) -> QPSolution:
    """The QP above for one robot: `u_nom` (2,), rows `g` (K, 2), `b` (K,), `active` (K,) bool
    (an inactive row is ignored: a neighbour out of range). Pure and vmappable."""
    k = g.shape[0]
    g = jnp.where(active[:, None], g, 0.0)
    b = jnp.where(active, b, -1.0)  # 0 . u >= -1 holds everywhere
    norm2 = jnp.sum(g * g, axis=-1)
    slack = g @ u_nom - b
    # the projections of u_nom onto each line g_k . u = b_k
    step = jnp.where(norm2 > 0.0, -slack / _safe(norm2), 0.0)
    projections = u_nom + step[:, None] * g
    # the intersections of each pair of lines (none where they are parallel)
    i, j = _pairs(k)
    det = g[i, 0] * g[j, 1] - g[i, 1] * g[j, 0]
    scale = _norm(norm2[i]) * _norm(norm2[j])
    crossing = jnp.abs(det) > 1e-12 * scale
    d = _safe(jnp.where(crossing, det, 0.0))
    x = (b[i] * g[j, 1] - b[j] * g[i, 1]) / d
    y = (g[i, 0] * b[j] - g[j, 0] * b[i]) / d
    vertices = jnp.stack([x, y], -1)
    candidates = jnp.concatenate([u_nom[None], projections, vertices])
    usable = jnp.concatenate([jnp.ones(1, bool), norm2 > 0.0, crossing])
    # each candidate's worst violation, relative to the row's scale there
    size = jnp.max(jnp.abs(jax.lax.stop_gradient(candidates)), axis=-1, keepdims=True)
    row_scale = _norm(norm2) * (1.0 + size) + jnp.abs(b) + 1e-300
    violation = jnp.max(
        jnp.where(active, (b - candidates @ g.T) / row_scale, -jnp.inf), axis=-1, initial=-jnp.inf
    )
    feasible = usable & (violation <= FEASIBLE)
    cost = jnp.sum((candidates - u_nom) ** 2, axis=-1)
    any_feasible = jnp.any(feasible)
    score = jnp.where(
        any_feasible,
        jnp.where(feasible, cost, jnp.inf),
        jnp.where(usable, violation, jnp.inf),
    )
    best = jnp.argmin(score)
    u = candidates[best]
    slack_at = (u @ g.T - b) / row_scale[best]
    n_active = jnp.sum(active & (jnp.abs(slack_at) <= FEASIBLE) & (norm2 > 0.0))
    return QPSolution(u, n_active, ~any_feasible)
