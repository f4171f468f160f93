"""One vector field for the whole fleet: the plant (eqs. 2, 3), the network (eq. 5) and every
follower's controller (eqs. 7-24), with all controller states integrated alongside the plant.

Data layout: robots are indexed 0..N-1; the root leader is kinematic (its velocity is
prescribed), every other robot is a follower with torque dynamics. Per-follower arrays have a
leading axis in ascending robot-index order (`ClosedLoop.followers`); each controller group is
vmapped over its followers.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .._disturbances import Disturbances
from ..control._base import FollowerController, Measurement, Oracle
from ..formation._geometry import pair_geometry, wrap_angle
from ..formation._reference import FormationReference
from ..network._attacks import NetworkAttacks
from ..network._attacks import received as received_data
from ..robots._dynamics import RobotParams, velocity_derivative
from ..robots._kinematics import unicycle_rates
from ..robots._leader import VelocityProfile


class FleetState(eqx.Module):
    """Everything that evolves. F = number of followers."""

    leader_pose: Array  # (3,) the root leader's (x, y, theta)
    pose: Array  # (F, 3)
    velocity: Array  # (F, 2) (v, omega)
    ctrl: tuple  # one state pytree per ControllerGroup, leaves with a leading group axis


class Record(NamedTuple):
    """What is saved at each output time (time axis added by the solver)."""

    pose: Array  # (N, 3) all robots
    velocity: Array  # (N, 2) all robots
    l: Array  # (F,) the rest per follower
    phi: Array
    psi: Array
    l_d: Array
    psi_d: Array
    e1: Array
    e2: Array
    e3: Array
    theta_r: Array
    a_hat: Array  # (F, 2)
    alpha: Array  # (F, 2)
    alpha_f: Array  # (F, 2)
    e4: Array  # (F, 2)
    rbf_out: Array  # (F, 2)
    W_norm: Array  # (F, 2)
    tau: Array  # (F, 2) right, left
    tau_d: Array  # (F, 2)
    attack: Array  # (F, 3) theta, v, omega
    received: Array  # (F, 3)


class ControllerGroup(eqx.Module):
    """Followers that run the same kind of controller, evaluated together under vmap."""

    slots: tuple[int, ...] = eqx.field(static=True)  # follower slots (positions in `followers`)
    controller: FollowerController  # leaves with a leading axis of len(slots)


class _Evaluation(NamedTuple):
    derivative: FleetState
    record: Record


class ClosedLoop(eqx.Module):
    """Static description of the fleet and its environment (the `args` of the vector field)."""

    root: int = eqx.field(static=True)
    followers: tuple[int, ...] = eqx.field(static=True)
    leaders: tuple[int, ...] = eqx.field(static=True)  # leader index of each follower
    robots: RobotParams  # leaves (F,)
    sensor_offset: Array  # (F,)
    reference: FormationReference
    leader_motion: VelocityProfile
    attacks: NetworkAttacks
    disturbances: Disturbances
    controllers: tuple[ControllerGroup, ...]  # together they cover every follower slot once

    @property
    def n_robots(self) -> int:
        return 1 + len(self.followers)

    def discontinuities(self) -> np.ndarray:
        """Every time at which the vector field may jump (for the solver's jump_ts)."""
        parts = [
            self.leader_motion.discontinuities(),
            self.attacks.discontinuities(),
            self.disturbances.discontinuities(),
            self.reference.discontinuities(),
        ]
        return np.unique(np.concatenate(parts))

    def _stacked_rows(self) -> np.ndarray:
        """For each follower, its leader's row in concat([root, followers...])."""
        row = {self.root: 0, **{k: 1 + s for s, k in enumerate(self.followers)}}
        return np.array([row[k] for k in self.leaders])

    def _all(self, root_value: Array, follower_values: Array) -> Array:
        """The root's and the followers' rows as one (N, ...) array in robot-index order."""
        stacked = jnp.concatenate([root_value[None], follower_values])
        order = np.argsort(np.array([self.root, *self.followers]))
        return stacked if np.all(order == np.arange(self.n_robots)) else stacked[order]

    def _measure(self, t: Array, y: FleetState):
        leader_vel = self.leader_motion(t)
        rows = self._stacked_rows()
        lead_pose = jnp.concatenate([y.leader_pose[None], y.pose])[rows]
        lead_vel = jnp.concatenate([leader_vel[None], y.velocity])[rows]
        poses = self._all(y.leader_pose, y.pose)
        velocities = self._all(leader_vel, y.velocity)
        geom = pair_geometry(lead_pose, y.pose, self.sensor_offset)
        transmitted = jnp.concatenate([lead_pose[:, 2:3], lead_vel], axis=-1)
        attack = self.attacks(t)
        received = received_data(transmitted, attack)  # eq. (5)
        ref, ref_dot = self.reference(t)
        n_f = len(self.followers)
        oracle = Oracle(params=self.robots, tau_d=self.disturbances(t), transmitted=transmitted)
        m = Measurement(
            l=geom.l,
            phi=geom.phi,
            theta=y.pose[:, 2],
            velocity=y.velocity,
            d=self.sensor_offset,
            l_d=ref[:, 0],
            psi_d=ref[:, 1],
            l_d_dot=ref_dot[:, 0],
            psi_d_dot=ref_dot[:, 1],
            t=jnp.full((n_f,), t),
            oracle=oracle,
        )
        return leader_vel, poses, velocities, geom, attack, received, m

    def initial_controller_state(self, y: FleetState) -> tuple:
        """Controller states at t = 0 from the robots' initial poses and velocities."""
        *_, received, m = self._measure(jnp.asarray(0.0), y)
        states = []
        for g in self.controllers:
            idx = np.array(g.slots)
            pick = jax.tree.map(lambda a, idx=idx: a[idx], (m, received))
            states.append(jax.vmap(type(g.controller).initial_state)(g.controller, *pick))
        return tuple(states)

    def _control(self, y: FleetState, m: Measurement, received: Array):
        """Every group's torques, state derivatives and signals, scattered to follower slots."""
        tau = jnp.zeros((len(self.followers), 2))
        signals, dots = None, []
        for g, state in zip(self.controllers, y.ctrl, strict=True):
            call = jax.vmap(type(g.controller).__call__)
            if g.slots == tuple(range(len(self.followers))):  # one group: no gather/scatter
                tau, dot_g, signals = call(g.controller, state, m, received)
                dots.append(dot_g)
                continue
            idx = np.array(g.slots)
            m_g, rec_g = jax.tree.map(lambda a, idx=idx: a[idx], (m, received))
            tau_g, dot_g, sig_g = call(g.controller, state, m_g, rec_g)
            tau = tau.at[idx].set(tau_g)
            dots.append(dot_g)
            if signals is None:
                signals = jax.tree.map(
                    lambda a: jnp.full((len(self.followers), *a.shape[1:]), jnp.nan, a.dtype),
                    sig_g,
                )
            signals = jax.tree.map(
                lambda full, part, idx=idx: full.at[idx].set(part), signals, sig_g
            )
        return tau, tuple(dots), signals

    def evaluate(self, t: Array, y: FleetState) -> _Evaluation:
        leader_vel, poses, velocities, geom, attack, received, m = self._measure(t, y)
        tau, ctrl_dot, sig = self._control(y, m, received)
        tau_d = self.disturbances(t)
        derivative = FleetState(
            leader_pose=unicycle_rates(y.leader_pose, leader_vel),
            pose=unicycle_rates(y.pose, y.velocity),
            velocity=velocity_derivative(self.robots, y.velocity, tau, tau_d),
            ctrl=ctrl_dot,
        )
        ref_psi = m.psi_d
        record = Record(
            pose=poses,
            velocity=velocities,
            l=geom.l,
            phi=geom.phi,
            psi=geom.psi,
            l_d=m.l_d,
            psi_d=ref_psi,
            e1=geom.l - m.l_d,
            e2=wrap_angle(geom.psi - ref_psi),  # true error (the controller's uses received theta)
            e3=sig.e3,
            theta_r=sig.theta_r,
            a_hat=sig.a_hat,
            alpha=sig.alpha,
            alpha_f=sig.alpha_f,
            e4=sig.e4,
            rbf_out=sig.rbf_out,
            W_norm=sig.W_norm,
            tau=tau,
            tau_d=tau_d,
            attack=attack,
            received=received,
        )
        return _Evaluation(derivative, record)

    def vector_field(self, t: Array, y: FleetState, args=None) -> FleetState:
        return self.evaluate(t, y).derivative

    def record(self, t: Array, y: FleetState, args=None) -> Record:
        return self.evaluate(t, y).record


def initial_fleet_state(loop: ClosedLoop, leader_pose: Array, poses: Array, velocities: Array):
    """FleetState at t = 0 with each controller's own initialisation (alpha_f(0) = alpha(0))."""
    y = FleetState(leader_pose=leader_pose, pose=poses, velocity=velocities, ctrl=())
    return FleetState(leader_pose, poses, velocities, loop.initial_controller_state(y))
