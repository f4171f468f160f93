"""The root leader: a kinematic unicycle (eq. 2) driven by prescribed velocity commands, and the
geometry that turns a waypoint path into such commands."""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax import Array

from .._signals import SignalSum


class VelocityProfile(eqx.Module):
    """Prescribed (v(t), omega(t)) of the root leader."""

    v: SignalSum
    omega: SignalSum

    def __call__(self, t: Array) -> Array:
        return jnp.stack([self.v(t), self.omega(t)])

    def discontinuities(self) -> np.ndarray:
        return np.union1d(self.v.discontinuities(), self.omega.discontinuities())


# ------------------------------------------------------------------ waypoint paths (geometry)
# A path through waypoints P0 ... Pn is flown at constant speed s: straight segments, and at each
# interior waypoint a circular arc of radius rho tangent to both segments. The arc of a turn by
# Delta starts and ends T = rho tan(|Delta|/2) before and after the waypoint (tangent length), lasts
# rho |Delta| / s and has omega = sign(Delta) s / rho. Under eq. (2) these constant (v, omega)
# pieces trace the path exactly (up to the integrator's error).


def _segments(points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lengths and headings of the segments, and the signed turn angle in (-pi, pi] at each
    interior waypoint."""
    p = np.asarray(points, dtype=np.float64)
    d = np.diff(p, axis=0)
    lengths = np.hypot(d[:, 0], d[:, 1])
    headings = np.arctan2(d[:, 1], d[:, 0])
    turns = -np.remainder(-np.diff(headings) + np.pi, 2.0 * np.pi) + np.pi  # wrap to (-pi, pi]
    return lengths, headings, turns


def _tangent_lengths(turns: np.ndarray, radius: float) -> np.ndarray:
    """T at every waypoint (0 at both ends)."""
    return np.concatenate([[0.0], radius * np.tan(np.abs(turns) / 2.0), [0.0]])


_UTURN = np.pi - 1e-6  # a turn this sharp has an (almost) infinite tangent length


def waypoint_problems(points, radius: float) -> list[tuple[str, str]]:
    """Why a waypoint path cannot be flown with arcs of `radius` (empty if it can): coinciding
    points, U-turns, and segments shorter than the tangent lengths of the turns at their ends."""
    lengths, _, turns = _segments(points)
    problems = [
        (f"points[{k + 1}]", f"coincides with points[{k}]")
        for k, length in enumerate(lengths)
        if not length > 0.0
    ]
    if problems:
        return problems
    for k, turn in enumerate(turns):
        if abs(turn) > _UTURN:
            problems.append((f"points[{k + 1}]", "reverses the direction (a 180 deg turn)"))
    if problems:
        return problems
    tangent = _tangent_lengths(turns, radius)
    for k, length in enumerate(lengths):
        need = tangent[k] + tangent[k + 1]
        if need > length * (1.0 + 1e-12):
            problems.append(
                (
                    f"points[{k + 1}]",
                    f"is {length:.6g} m from points[{k}], but the turns at its ends need "
                    f"{need:.6g} m with turn_radius = {radius:g} m: move the points apart or "
                    "reduce turn_radius",
                )
            )
    return problems


class PathPiece(NamedTuple):
    """omega on [start, end) (an arc of the path); v is the path speed throughout."""

    start: float
    end: float
    omega: float


def waypoint_profile(points, speed: float, radius: float) -> tuple[list[PathPiece], float]:
    """The arcs of a feasible waypoint path (see waypoint_problems) and the arrival time at the
    last waypoint: the leader drives at `speed` on [0, arrival) and stops there."""
    lengths, _, turns = _segments(points)
    tangent = _tangent_lengths(turns, radius)
    t, arcs = 0.0, []
    for k, length in enumerate(lengths):
        t += (length - tangent[k] - tangent[k + 1]) / speed
        if k < len(turns) and turns[k] != 0.0:
            duration = radius * abs(turns[k]) / speed
            arcs.append(PathPiece(t, t + duration, float(np.sign(turns[k]) * speed / radius)))
            t += duration
    return arcs, t


def initial_heading(points) -> float:
    """The heading of the first segment: the root leader must start at points[0] facing it."""
    return float(_segments(points)[1][0])
