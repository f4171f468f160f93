"""The safety filter: between a follower's controller and its body, it changes the commanded
wheel torques as little as possible so that no barrier is crossed (docs/safety.md).

`SafetyFilter` is the seam (phalanx.register_safety_filter): a filter maps what it sees of the
fleet (`Scene`) and the controllers' torques to the torques the bodies get. `BarrierFilter`
("barrier" in [safety]) is phalanx's own: a decentralised filter, one planar QP per follower
(safety/_qp.py) over the high-order barriers of safety/_barriers.py.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ..robots._dynamics import RobotParams, velocity_derivative
from ._barriers import (
    PointAhead,
    Row,
    keep_off_segments,
    keep_out,
    kinematics,
    point_ahead,
    stay_within,
)
from ._obstacles import Obstacles, Offsets, nearest_on_segments
from ._qp import solve_planar_qp


class Scene(NamedTuple):
    """What a safety filter sees at one instant (robots in robot-index order, N; followers
    in slot order, F). Leaves are arrays; the index maps are numpy (static)."""

    t: Array
    poses: Array  # (N, 3)
    velocities: Array  # (N, 2)
    params: RobotParams  # (F,) each follower's body model (eq. 3)
    look_ahead: Array  # (F,) [m] the distance a of the barrier's point ahead
    radius: Array  # (N,) [m] each robot's body radius
    filtered: np.ndarray  # (F,) bool: the follower's command goes through the filter
    rows: np.ndarray  # (F,) the follower's robot index
    leader_rows: np.ndarray  # (F,) its leader's robot index
    root: int  # the root leader's robot index
    root_acceleration: Array  # (2,) the root's (v', omega') as prescribed
    sensing_range: Array  # (F,) [m] keep the leader within it (inf: no such barrier)
    obstacles: Obstacles | None
    offsets: Offsets | None  # the obstacles' motion at t


class Filtered(NamedTuple):
    """A filter's answer: the torques and, per follower (F,), what it did."""

    tau: Array  # (F, 2) the torques the bodies get
    barrier: Array  # (F,) the least barrier value among the follower's rows [m^2] (inf: none)
    active: Array  # (F,) rows holding with equality at the solution
    infeasible: Array  # (F,) 1.0 where no torque satisfied every row


class SafetyFilter(eqx.Module):
    """A safety filter kind: `__call__(scene, tau_nominal) -> Filtered`. Pure and traceable;
    it runs at every control sample of the sampled-data engine and in every evaluation of
    the continuous one."""

    def __call__(self, scene: Scene, tau_nominal: Array) -> Filtered:
        raise NotImplementedError


class BarrierFilter(SafetyFilter):
    """High-order control barrier functions at the point ahead (safety/_barriers.py), for
    robot-robot distance, robot-obstacle distance and the leader's sensing range; per
    follower the `rows` rows least satisfied by its nominal torque enter an exact planar QP
    (safety/_qp.py)."""

    k1: Array | float = 4.0  # [1/s] the barrier's class-K gains
    k2: Array | float = 4.0
    margin: Array | float = 0.05  # [m] added to every keep-out radius
    rows: int = eqx.field(static=True, default=6)  # rows per follower in its QP
    # the QP's cost of a change of the wheels' common torque (braking, speeding up) relative
    # to one of their difference (turning): above 1 the filter steers round before it brakes,
    # which breaks the deadlock of two robots meeting head-on (docs/safety.md)
    turn_preference: Array | float = 10.0

    def __call__(self, scene: Scene, tau_nominal: Array) -> Filtered:
        n_f = tau_nominal.shape[0]
        predicted = _predicted_points(scene, tau_nominal)
        g, b, h, valid = jax.vmap(lambda slot: self._rows(scene, predicted, slot))(jnp.arange(n_f))
        keep = jnp.asarray(scene.filtered)
        # each row's slack under the nominal torque, relative to the row's size
        norm = jnp.sqrt(jnp.sum(g * g, -1) + 1e-300)
        slack = jnp.where(valid, (jnp.einsum("fkc,fc->fk", g, tau_nominal) - b) / norm, jnp.inf)
        barrier = jnp.where(keep, jnp.min(jnp.where(valid, h, jnp.inf), axis=-1), jnp.inf)
        zero = jnp.zeros(n_f)

        def untouched(_):
            return tau_nominal, zero, zero

        def solved(_):
            out = jax.vmap(self._solve)(g, b, valid, slack, tau_nominal)
            tau = jnp.where(keep[:, None], out[0], tau_nominal)
            return tau, jnp.where(keep, out[1], 0.0), jnp.where(keep, out[2], 0.0)

        # no QP where every filtered follower's torque already satisfies every row: the usual
        # case, and the nominal torque is the QP's answer there (bit for bit)
        needed = jnp.any(keep[:, None] & valid & (slack < 0.0))
        tau, active, infeasible = jax.lax.cond(needed, solved, untouched, None)
        return Filtered(tau=tau, barrier=barrier, active=active, infeasible=infeasible)

    def _rows(self, scene: Scene, predicted: _Predicted, slot: Array):
        """One follower's rows (g, b, h, valid), (M, ...): every robot, obstacle, sensing."""
        me_row = jnp.asarray(scene.rows)[slot]
        a = scene.look_ahead[slot]
        me = PointAhead(predicted.p[me_row], predicted.p_dot[me_row], predicted.P[slot],
                        predicted.q[slot])  # fmt: skip
        rows = [self._robot_rows(scene, predicted, me, me_row, a)]
        if scene.obstacles is not None and scene.obstacles.count:
            rows.append(self._obstacle_rows(scene, me, me_row, a))
        rows.append(self._sensing_row(scene, predicted, me, slot))
        g = jnp.concatenate([r.g for r in rows])
        b = jnp.concatenate([r.b for r in rows])
        h = jnp.concatenate([r.h for r in rows])
        valid = jnp.isfinite(h) & jnp.isfinite(b)
        return jnp.where(valid[:, None], g, 0.0), jnp.where(valid, b, 0.0), h, valid

    def _solve(self, g: Array, b: Array, valid: Array, slack: Array, tau_nom: Array):
        """One follower's QP over its `rows` least satisfied rows: (tau, active, infeasible)."""
        k = min(self.rows, g.shape[0])
        pick = _least(slack, k)
        # the QP in u = T tau: |u - u_nom|^2 weighs the common and the differential torque
        w = jnp.sqrt(jnp.asarray(self.turn_preference, tau_nom.dtype))
        r = 1.0 / jnp.sqrt(2.0)
        T = r * jnp.array([[w, w], [1.0, -1.0]])
        T_inv = r * jnp.array([[1.0 / w, 1.0], [1.0 / w, -1.0]])
        sol = solve_planar_qp(T @ tau_nom, g[pick] @ T_inv, b[pick], valid[pick])
        tau = jnp.where(sol.active > 0, T_inv @ sol.u, tau_nom)  # exactly the nominal if free
        return tau, sol.active.astype(tau_nom.dtype), sol.infeasible.astype(tau_nom.dtype)

    def _robot_rows(self, scene: Scene, predicted: _Predicted, me: PointAhead, me_row: Array,
                    a: Array) -> Row:  # fmt: skip
        """Keep-out rows against every other robot's point (its centre for the root)."""
        n = scene.poses.shape[0]
        filtered_robot = np.zeros(n, bool)
        filtered_robot[scene.rows[scene.filtered]] = True
        share = jnp.where(jnp.asarray(filtered_robot), 0.5, 1.0)
        reach = scene.radius[me_row] + a + scene.radius + predicted.look_ahead + self.margin
        row = keep_out(me, predicted.p, predicted.p_dot, predicted.p_ddot, reach, share,
                       self.k1, self.k2)  # fmt: skip
        itself = jnp.arange(n) == me_row
        return Row(row.g, row.b, jnp.where(itself, jnp.inf, row.h))

    def _obstacle_rows(self, scene: Scene, me: PointAhead, me_row: Array, a: Array) -> Row:
        obstacles, off = scene.obstacles, scene.offsets
        assert obstacles is not None and off is not None  # only called with obstacles
        grow = scene.radius[me_row] + a + self.margin
        parts = []
        if obstacles.disc_owner:
            discs = obstacles.discs
            centre = discs[:, :2] + obstacles.disc_offsets(off.position)
            parts.append(
                keep_out(
                    me,
                    centre,
                    obstacles.disc_offsets(off.velocity),
                    obstacles.disc_offsets(off.acceleration),
                    discs[:, 2] + grow,
                    jnp.ones(discs.shape[0]),
                    self.k1,
                    self.k2,
                )
            )
        if obstacles.segment_owner:
            shift = obstacles.segment_offsets(off.position)
            moved = obstacles.segments + jnp.concatenate([shift, shift], -1)
            nearest, tangent, inside = nearest_on_segments(me.p, moved)
            parts.append(
                keep_off_segments(me, nearest, tangent, inside,
                                  obstacles.segment_offsets(off.velocity),
                                  obstacles.segment_offsets(off.acceleration),
                                  jnp.broadcast_to(grow, inside.shape), self.k1, self.k2)
            )  # fmt: skip
        return Row(*(jnp.concatenate(x) for x in zip(*parts, strict=True)))

    def _sensing_row(self, scene: Scene, predicted: _Predicted, me: PointAhead,
                     slot: Array) -> Row:  # fmt: skip
        lead = jnp.asarray(scene.leader_rows)[slot]
        reach = scene.sensing_range[slot]
        row = stay_within_centre(me, predicted, lead, reach, self.k1, self.k2)
        return Row(row.g, row.b, jnp.where(jnp.isfinite(reach), row.h, jnp.inf))


def _least(slack: Array, k: int) -> Array:
    """The indices of the k least values, by k passes of argmin (on a CPU, cheaper than
    lax.top_k's sort for a few rows out of some fifty)."""
    picked = []
    for _ in range(k):
        i = jnp.argmin(slack)
        picked.append(i)
        slack = jnp.where(jnp.arange(slack.shape[0]) == i, jnp.inf, slack)
    return jnp.stack(picked)


def stay_within_centre(me: PointAhead, predicted: _Predicted, lead: Array, reach: Array,
                       k1, k2) -> Row:  # fmt: skip
    """`stay_within` of the leader's centre (a finite stand-in where there is no range)."""
    finite = jnp.where(jnp.isfinite(reach), reach, 1.0)
    return stay_within(me, predicted.centre[lead], predicted.centre_dot[lead],
                       predicted.centre_ddot[lead], finite, k1, k2)  # fmt: skip


class _Predicted(NamedTuple):
    """Every robot's point ahead and centre with the accelerations its nominal command (the
    root: its prescribed motion) gives, (N, 2) each: what a follower assumes of the others."""

    look_ahead: Array  # (N,) 0 for the root: its centre
    p: Array
    p_dot: Array
    p_ddot: Array
    centre: Array
    centre_dot: Array
    centre_ddot: Array
    P: Array  # (F, 2, 2) each follower's point-ahead acceleration as P tau + q
    q: Array  # (F, 2)


def _predicted_points(scene: Scene, tau_nominal: Array) -> _Predicted:
    n = scene.poses.shape[0]
    rows = scene.rows

    def follower(params, pose, velocity, a, tau):
        me = point_ahead(params, pose, velocity, a)
        accel = velocity_derivative(params, velocity, tau, jnp.zeros(2))
        centre = kinematics(pose, velocity, jnp.zeros_like(a), accel)
        return (me.p, me.p_dot, me.acceleration(tau), *centre), (me.P, me.q)

    parts, (P, q) = jax.vmap(follower)(scene.params, scene.poses[rows], scene.velocities[rows],
                                       scene.look_ahead, tau_nominal)  # fmt: skip
    zero = jnp.zeros(())
    root = kinematics(scene.poses[scene.root], scene.velocities[scene.root], zero,
                      scene.root_acceleration)  # fmt: skip
    out = []
    for k, value in enumerate(parts):
        full = jnp.zeros((n, 2)).at[rows].set(value)
        out.append(full.at[scene.root].set(root[k % 3]))
    look = jnp.zeros(n).at[rows].set(scene.look_ahead)
    p, p_dot, p_ddot, centre, centre_dot, centre_ddot = out
    return _Predicted(look, p, p_dot, p_ddot, centre, centre_dot, centre_ddot, P, q)
