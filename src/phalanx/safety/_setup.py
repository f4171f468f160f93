"""What a built fleet knows of its safety: the robots' radii, the obstacles, and the filter
between each follower's controller and its body (None: none). The engine calls `filter_torques`
where a command leaves the controllers and `safety_record` where it records a sample."""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ..robots._dynamics import RobotParams
from ._filter import Filtered, SafetyFilter, Scene
from ._obstacles import Clearance, Obstacles, clearance


class Safety(eqx.Module):
    """The fleet's bodies as discs among obstacles, and its safety filter."""

    radius: Array  # (N,) [m] robot-index order
    obstacles: Obstacles | None
    filter: SafetyFilter | None
    filtered: tuple[bool, ...] = eqx.field(static=True)  # (F,) through the filter
    look_ahead: Array  # (F,) [m] the filter's point ahead of each follower's axle
    sensing_range: Array  # (F,) [m] inf: no sensing-range barrier


class FilterRecord(NamedTuple):
    """What the filter did at a follower's last sample, (F, ...) each."""

    tau_nominal: Array  # (F, 2) the controller's torques before the filter
    effort: Array  # (F,) |tau - tau_nominal| [N m]
    barrier: Array  # (F,) the least barrier value of its rows [m^2]
    active: Array  # (F,)
    infeasible: Array  # (F,)


class SafetyRecord(NamedTuple):
    """The recorded sample's safety: every robot's clearances, and the filter's record."""

    clearance: Clearance  # (N,) each
    filter: FilterRecord | None


def filter_record(tau_nominal: Array, out: Filtered) -> FilterRecord:
    effort = jnp.sqrt(jnp.sum((out.tau - tau_nominal) ** 2, -1))
    return FilterRecord(tau_nominal, effort, out.barrier, out.active, out.infeasible)


def unfiltered_record(tau_nominal: Array) -> FilterRecord:
    """The record of a sample before any command: nothing filtered."""
    n = tau_nominal.shape[0]
    return FilterRecord(tau_nominal, jnp.zeros(n), jnp.full(n, jnp.inf), jnp.zeros(n),
                        jnp.zeros(n))  # fmt: skip


def scene_of(safety: Safety, t: Array, poses: Array, velocities: Array, params: RobotParams,
             rows: np.ndarray, leader_rows: np.ndarray, root: int,
             root_acceleration: Array) -> Scene:  # fmt: skip
    obstacles = safety.obstacles
    offsets = None if obstacles is None else obstacles.offsets(t)
    return Scene(
        t=t,
        poses=poses,
        velocities=velocities,
        params=params,
        look_ahead=safety.look_ahead,
        radius=safety.radius,
        filtered=np.array(safety.filtered, bool),
        rows=rows,
        leader_rows=leader_rows,
        root=root,
        root_acceleration=root_acceleration,
        sensing_range=safety.sensing_range,
        obstacles=obstacles,
        offsets=offsets,
    )


def filter_torques(safety: Safety, scene: Scene, tau_nominal: Array) -> tuple[Array, FilterRecord]:
    """The torques the bodies get and the filter's record (no filter: the nominal ones)."""
    if safety.filter is None:
        return tau_nominal, unfiltered_record(tau_nominal)
    out = safety.filter(scene, tau_nominal)
    return out.tau, filter_record(tau_nominal, out)


def safety_record(
    safety: Safety, t: Array, poses: Array, held: FilterRecord | None
) -> SafetyRecord:
    """The sample's safety record from the true poses (N, 3)."""
    gap = clearance(safety.obstacles, t, poses[:, :2], safety.radius)
    return SafetyRecord(gap, held if safety.filter is not None else None)


def derivative(f, t: Array) -> Array:
    """df/dt at t of a function of time (the root's prescribed acceleration)."""
    return jax.jvp(f, (t,), (jnp.ones_like(t),))[1]
