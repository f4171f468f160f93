"""One vector field for the whole fleet: the plant (eqs. 2, 3), the network (eq. 5) and every
follower's controller (eqs. 7-24), with all controller states integrated alongside the plant.

Data layout: robots are indexed 0..N-1; the root leader is kinematic (its velocity is
prescribed), every other robot is a follower with torque dynamics. Per-follower arrays have a
leading axis in `FormationGraph.followers` order; the controller is vmapped over that axis.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ..control.secure import Measurement, SecureController, SecureState
from ..disturbances import Disturbances
from ..formation.geometry import pair_geometry, wrap_angle
from ..formation.reference import FormationReference
from ..network.attacks import NetworkAttacks
from ..robots.dynamics import RobotParams, velocity_derivative
from ..robots.kinematics import unicycle_rates
from ..robots.leader import VelocityProfile


class FleetState(eqx.Module):
    """Everything that evolves. F = number of followers."""

    leader_pose: Array  # (3,) the root leader's (x, y, theta)
    pose: Array  # (F, 3)
    velocity: Array  # (F, 2) (v, omega)
    ctrl: SecureState  # leaves with a leading F axis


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
    controller: SecureController  # leaves (F,) for gains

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

    def _all(self, root_value: Array, follower_values: Array) -> Array:
        """Scatter the root's and the followers' rows into one (N, ...) array."""
        out = jnp.zeros((self.n_robots, *follower_values.shape[1:]), follower_values.dtype)
        out = out.at[self.root].set(root_value)
        return out.at[np.array(self.followers)].set(follower_values)

    def _measure(self, t: Array, y: FleetState):
        leader_vel = self.leader_motion(t)
        poses = self._all(y.leader_pose, y.pose)
        velocities = self._all(leader_vel, y.velocity)
        idx = np.array(self.leaders)
        lead_pose, lead_vel = poses[idx], velocities[idx]
        geom = pair_geometry(lead_pose, y.pose, self.sensor_offset)
        transmitted = jnp.concatenate([lead_pose[:, 2:3], lead_vel], axis=-1)
        attack = self.attacks(t)
        received = transmitted + attack  # eq. (5)
        ref, ref_dot = self.reference(t)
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
        )
        return leader_vel, poses, velocities, geom, attack, received, m

    def initial_controller_state(self, y: FleetState) -> SecureState:
        """Controller states at t = 0 from the robots' initial poses and velocities."""
        *_, received, m = self._measure(jnp.asarray(0.0), y)
        return jax.vmap(SecureController.initial_state)(self.controller, m, received)

    def evaluate(self, t: Array, y: FleetState) -> _Evaluation:
        leader_vel, poses, velocities, geom, attack, received, m = self._measure(t, y)
        tau, ctrl_dot, sig = jax.vmap(SecureController.__call__)(
            self.controller, y.ctrl, m, received
        )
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
            theta_r=y.ctrl.theta_r,
            a_hat=y.ctrl.a_hat,
            alpha=sig.alpha,
            alpha_f=y.ctrl.alpha_f,
            e4=sig.e4,
            rbf_out=sig.rbf_out,
            W_norm=jnp.linalg.norm(y.ctrl.W, axis=-1),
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
    """FleetState at t = 0 with the controller states of the paper's initialisation."""
    ctrl_placeholder = SecureState(
        theta_r=poses[:, 2],
        alpha_f=jnp.zeros((len(loop.followers), 2)),
        a_hat=jnp.zeros((len(loop.followers), 2)),
        W=jnp.zeros((len(loop.followers), 2, loop.controller.basis.size)),
    )
    y = FleetState(leader_pose=leader_pose, pose=poses, velocity=velocities, ctrl=ctrl_placeholder)
    return eqx.tree_at(lambda s: s.ctrl, y, loop.initial_controller_state(y))
