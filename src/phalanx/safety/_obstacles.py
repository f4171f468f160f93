"""Obstacles in the plane ([[obstacles]]): circles, polygons and walls, each at rest or moving
rigidly by an offset (x(t), y(t)) of signals. The engine sees two primitives: discs and
segments (a polygon is its edges, a wall its pieces), each tagged with its obstacle's number.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .._signals import SignalSum


class Motion(eqx.Module):
    """One obstacle's rigid offset from where the scenario puts it: (x(t), y(t)) [m]."""

    x: SignalSum
    y: SignalSum

    def __call__(self, t: Array) -> Array:
        return jnp.stack([self.x(t), self.y(t)])

    def discontinuities(self) -> np.ndarray:
        return np.union1d(self.x.discontinuities(), self.y.discontinuities())


class Offsets(NamedTuple):
    """Every obstacle's offset at t and its first two time derivatives, (O, 2) each."""

    position: Array
    velocity: Array
    acceleration: Array


class Obstacles(eqx.Module):
    """Every obstacle as discs and segments (at rest), and how each obstacle moves."""

    discs: Array  # (C, 3) centre x, y and radius [m]
    segments: Array  # (S, 4) x0, y0, x1, y1 [m]
    disc_owner: tuple[int, ...] = eqx.field(static=True)  # (C,) obstacle number of each disc
    segment_owner: tuple[int, ...] = eqx.field(static=True)  # (S,)
    count: int = eqx.field(static=True)  # O, the number of obstacles
    motions: tuple[Motion | None, ...] = ()  # (O,) None: at rest

    def discontinuities(self) -> np.ndarray:
        parts = [m.discontinuities() for m in self.motions if m is not None]
        return np.unique(np.concatenate(parts)) if parts else np.zeros(0)

    def offsets(self, t: Array) -> Offsets:
        """Each obstacle's offset, velocity and acceleration at t (zero for one at rest)."""
        zero = jnp.zeros((self.count, 2))
        moving = [k for k, m in enumerate(self.motions) if m is not None]
        if not moving:
            return Offsets(zero, zero, zero)

        def position(s):
            return jnp.stack([self.motions[k](s) for k in moving])

        def velocity(s):
            return jax.jvp(position, (s,), (jnp.ones_like(s),))

        (p, v), (_, a) = jax.jvp(velocity, (t,), (jnp.ones_like(t),))
        idx = np.array(moving)
        return Offsets(zero.at[idx].set(p), zero.at[idx].set(v), zero.at[idx].set(a))

    def disc_offsets(self, off: Array) -> Array:
        return off[np.array(self.disc_owner, int)] if self.disc_owner else jnp.zeros((0, 2))

    def segment_offsets(self, off: Array) -> Array:
        return off[np.array(self.segment_owner, int)] if self.segment_owner else jnp.zeros((0, 2))


def nearest_on_segments(p: Array, segments: Array) -> tuple[Array, Array, Array]:
    """For a point p (2,): the nearest point of each segment (S, 2), the segments' unit
    tangents (S, 2), and whether the nearest point lies inside the segment (S,) (else at an
    end)."""
    a, b = segments[:, :2], segments[:, 2:]
    ab = b - a
    length2 = jnp.sum(ab * ab, -1)
    s = jnp.sum((p - a) * ab, -1) / jnp.where(length2 > 0, length2, 1.0)
    inside = (s > 0.0) & (s < 1.0)
    q = a + jnp.clip(s, 0.0, 1.0)[:, None] * ab
    tangent = ab / jnp.sqrt(jnp.where(length2 > 0, length2, 1.0))[:, None]
    return q, tangent, inside


def _safe_norm(x: Array) -> Array:
    n2 = jnp.sum(x * x, -1)
    return jnp.where(n2 > 0, jnp.sqrt(jnp.where(n2 > 0, n2, 1.0)), 0.0)


class Clearance(NamedTuple):
    """Per robot (N,): the gap to the nearest other robot and to the nearest obstacle (centre
    distance minus the radii) [m], and which robot (index) and obstacle (number) that is."""

    robots: Array
    obstacles: Array
    nearest_robot: Array
    nearest_obstacle: Array


def clearance(obstacles: Obstacles | None, t: Array, centres: Array, radius: Array) -> Clearance:
    """The robots' clearances at t from their centres (N, 2) and radii (N,): +inf where there
    is nothing (a single robot, no obstacle)."""
    n = centres.shape[0]
    gap = _safe_norm(centres[:, None] - centres[None]) - (radius[:, None] + radius[None])
    gap = jnp.where(np.eye(n, dtype=bool), jnp.inf, gap)
    robots = jnp.min(gap, axis=1)
    nearest_robot = jnp.argmin(gap, axis=1).astype(centres.dtype)
    if obstacles is None or obstacles.count == 0:
        inf = jnp.full(n, jnp.inf)
        return Clearance(robots, inf, nearest_robot, jnp.full(n, jnp.nan))
    off = obstacles.offsets(t).position
    per = jnp.full((n, obstacles.count), jnp.inf)
    if obstacles.disc_owner:
        discs = obstacles.discs
        centre = discs[:, :2] + obstacles.disc_offsets(off)
        d = _safe_norm(centres[:, None] - centre[None]) - discs[None, :, 2] - radius[:, None]
        per = per.at[:, np.array(obstacles.disc_owner)].min(d)
    if obstacles.segment_owner:
        shift = obstacles.segment_offsets(off)
        moved = obstacles.segments + jnp.concatenate([shift, shift], -1)

        def to_segments(p):
            q, _, _ = nearest_on_segments(p, moved)
            return _safe_norm(p - q)

        d = jax.vmap(to_segments)(centres) - radius[:, None]
        per = per.at[:, np.array(obstacles.segment_owner)].min(d)
    return Clearance(
        robots,
        jnp.min(per, axis=1),
        nearest_robot,
        jnp.argmin(per, axis=1).astype(centres.dtype),
    )
