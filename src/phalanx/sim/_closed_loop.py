"""One vector field for the whole fleet: the robots' bodies (the Plant seam, eqs. 2-3 for the
paper's robot), the network (eq. 5) and every follower's controller (eqs. 7-24), with all
controller states integrated alongside the plants.

Data layout: robots are indexed 0..N-1; the root leader is a kinematic unicycle driven by its
prescribed velocity profile, every other robot is a follower. Per-follower arrays have a leading
axis in ascending robot-index order (`ClosedLoop.followers`, "slots"). Followers are grouped
twice, by plant and by controller (objects of equal structure stacked, plants/ and control/),
and each group is vmapped over its followers; a group that covers every follower in order needs
no gather or scatter.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .._disturbances import Disturbances
from ..control._base import ControllerSignals, FollowerController, Measurement, Oracle
from ..detect._onboard import DetectionRecord
from ..formation._geometry import PairGeometry, pair_geometry, wrap_angle
from ..formation._reference import FormationReference
from ..hardware._actuators import Actuators
from ..network._attacks import NetworkAttacks
from ..network._attacks import received as received_data
from ..plants._base import Plant
from ..robots._dynamics import RobotParams
from ..robots._kinematics import unicycle_rates
from ..robots._leader import VelocityProfile
from ..safety._setup import (
    FilterRecord,
    Safety,
    SafetyRecord,
    filter_torques,
    safety_record,
    scene_of,
)
from ..safety._setup import derivative as time_derivative


class FleetState(eqx.Module):
    """Everything that evolves."""

    leader_pose: Array  # (3,) the root leader's (x, y, theta)
    plants: tuple  # one state pytree per PlantGroup, leaves with a leading group axis
    ctrl: tuple  # one state pytree per ControllerGroup, leaves with a leading group axis
    motors: Array | None = None  # (F, 2) the lagged wheel torques (hardware/_actuators.py)


class Record(NamedTuple):
    """What is saved at each output time (time axis added by the solver); io/_variables.py
    declares the result variable of each field."""

    pose: Array  # (N, 3) all robots
    velocity: Array  # (N, 2) all robots
    l: Array  # (F,) the rest per follower
    phi: Array
    psi: Array
    l_d: Array
    psi_d: Array
    e1: Array  # the true errors (a controller's own use the leader heading as received)
    e2: Array
    controller: ControllerSignals  # leaves (F, ...)
    tau: Array  # (F, 2) right, left: the command
    tau_d: Array  # (F, 2)
    attack: Array  # (F, 3) theta, v, omega
    received: Array  # (F, 3)
    tau_applied: Array | None = None  # (F, 2) at the wheels, after limit and lag; None: = tau
    measured: Array | None = None  # (F, 5) l, phi, theta, v, omega as the sensors gave them at
    # the follower's last sample (hardware/_sensors.CHANNELS); None: exact sensors
    link: LinkRecord | None = None  # the network's side of each follower's link; None: none
    detection: DetectionRecord | None = None  # each follower's residual, statistic and alarm
    # at its last sample (detect/); None: no [detector]
    safety: SafetyRecord | None = None  # clearances and the safety filter's record (safety/);
    # None: no obstacles, radii or filter


class LinkRecord(NamedTuple):
    """What happened on each follower's incoming link (network/_channel.py), at an output time."""

    age: Array  # (F,) [s] how old the packet the controller last used is (t - its send time)
    sent: Array  # (F,) packets broadcast on the link so far
    lost: Array  # (F,) of them lost (the loss model or a denial of service)
    dos: Array  # (F,) 1.0 while a denial-of-service window is open, else 0.0
    replay: Array  # (F,) 1.0 while a replay window is open, else 0.0
    attack_sent: Array  # (F, 3) the false data the attacker puts on the link now (eq. 5);
    # it reaches the follower only in a packet that is delivered
    out_of_range: Array | None = None  # (F,) 1.0 while the link's ends are farther apart than
    # its range (its packets are lost: a connectivity break); None: no link has a range


class Snapshot(NamedTuple):
    """The fleet at one instant (`ClosedLoop.measure`): the truth and what exact sensors and an
    undelayed network give each follower."""

    leader_velocity: Array  # (2,) the root leader's prescribed (v, omega)
    poses: Array  # (N, 3) all robots, robot-index order
    velocities: Array  # (N, 2)
    geometry: PairGeometry  # per follower, eq. (1), from the true poses
    attack: Array  # (F, 3) the false data on each follower's link now (eq. 5)
    received: Array  # (F, 3) what each follower receives with no delay or loss (eq. 5)
    measurement: Measurement  # exact; leaves (F, ...)


def record_of(loop: ClosedLoop, t: Array, truth: Snapshot, signals: ControllerSignals,
              tau: Array, received: Array, motors: Array | None, attack: Array | None = None,
              measured: Array | None = None, link: LinkRecord | None = None,
              detection: DetectionRecord | None = None,
              filtered: FilterRecord | None = None) -> Record:  # fmt: skip
    """The recorded sample at `t`, the one place every engine builds it: the true poses,
    geometry and errors of `truth`, the controllers' `signals`, the torque command `tau`, with
    actuators the torque that reaches the wheels (the `motors`' state), and what the
    controllers used as `received` with the false data in it, `attack` (None: the false data
    of `truth`, sent and received at t). A sampled loop adds what its sensors `measured` and
    its network's `link` and its detectors' `detection`; with obstacles or a safety filter,
    the clearances and what the filter did, `filtered` (NaN torques on a velocity plant: none
    acts)."""
    tau_d = loop.disturbances(t)
    applied = None if loop.actuators is None else loop.applied_torque(tau, motors)
    torque_input = loop.torque_input()
    if not torque_input.all():
        tau = jnp.where(torque_input[:, None], tau, jnp.nan)
        tau_d = jnp.where(torque_input[:, None], tau_d, jnp.nan)
        if applied is not None:
            applied = jnp.where(torque_input[:, None], applied, jnp.nan)
    geom, m = truth.geometry, truth.measurement
    safety = None if loop.safety is None else safety_record(loop.safety, t, truth.poses, filtered)
    return Record(
        pose=truth.poses,
        velocity=truth.velocities,
        l=geom.l,
        phi=geom.phi,
        psi=geom.psi,
        l_d=m.l_d,
        psi_d=m.psi_d,
        e1=geom.l - m.l_d,
        e2=wrap_angle(geom.psi - m.psi_d),
        controller=signals,
        tau=tau,
        tau_d=tau_d,
        attack=truth.attack if attack is None else attack,
        received=received,
        tau_applied=applied,
        measured=measured,
        link=link,
        detection=detection,
        safety=safety,
    )


class ControllerGroup(eqx.Module):
    """Followers that run the same kind of controller, evaluated together under vmap."""

    slots: tuple[int, ...] = eqx.field(static=True)  # follower slots (positions in `followers`)
    controller: FollowerController  # leaves with a leading axis of len(slots)


class PlantGroup(eqx.Module):
    """Followers with the same kind of body, integrated together under vmap."""

    slots: tuple[int, ...] = eqx.field(static=True)
    plant: Plant  # leaves with a leading axis of len(slots)


class _Evaluation(NamedTuple):
    derivative: FleetState
    record: Record


class ClosedLoop(eqx.Module):
    """Static description of the fleet and its environment (the `args` of the vector field)."""

    root: int = eqx.field(static=True)
    followers: tuple[int, ...] = eqx.field(static=True)
    leaders: tuple[int, ...] = eqx.field(static=True)  # leader index of each follower
    plants: tuple[PlantGroup, ...]  # together they cover every follower slot once
    sensor_offset: Array  # (F,)
    reference: FormationReference
    leader_motion: VelocityProfile
    attacks: NetworkAttacks
    disturbances: Disturbances
    controllers: tuple[ControllerGroup, ...]  # together they cover every follower slot once
    actuators: Actuators | None = None  # motor limits and lag; None: the torque as commanded
    safety: Safety | None = None  # radii, obstacles and the safety filter; None: none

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
        if self.safety is not None and self.safety.obstacles is not None:
            parts.append(self.safety.obstacles.discontinuities())
        return np.unique(np.concatenate(parts))

    def leader_rows(self) -> np.ndarray:
        """For each follower, its leader's row in concat([root, followers...])."""
        row = {self.root: 0, **{k: 1 + s for s, k in enumerate(self.followers)}}
        return np.array([row[k] for k in self.leaders])

    def _all(self, root_value: Array, follower_values: Array) -> Array:
        """The root's and the followers' rows as one (N, ...) array in robot-index order."""
        stacked = jnp.concatenate([root_value[None], follower_values])
        order = np.argsort(np.array([self.root, *self.followers]))
        return stacked if np.all(order == np.arange(self.n_robots)) else stacked[order]

    # ----------------------------------------------------------- per-follower views of groups
    def whole(self, slots: tuple[int, ...]) -> bool:
        return slots == tuple(range(len(self.followers)))

    def scatter(self, parts: list[tuple[tuple[int, ...], Array]], fill=jnp.nan) -> Array:
        """(F, ...) from per-group values (slots, (len(slots), ...)); `fill` where no group is."""
        if len(parts) == 1 and self.whole(parts[0][0]):
            return parts[0][1]
        first = parts[0][1]
        out = jnp.full((len(self.followers), *first.shape[1:]), fill, first.dtype)
        for slots, values in parts:
            out = out.at[np.array(slots)].set(values)
        return out

    def scatter_tree(self, parts: Sequence[tuple[tuple[int, ...], Any]]):
        """`scatter` of every leaf of per-group pytrees of one structure (slots, tree)."""
        if len(parts) == 1 and self.whole(parts[0][0]):
            return parts[0][1]
        slots = [s for s, _ in parts]
        return jax.tree.map(
            lambda *leaves: self.scatter(list(zip(slots, leaves, strict=True))),
            *[tree for _, tree in parts],
        )

    def pick(self, slots: tuple[int, ...], tree):
        """The rows of `slots` of every (F, ...) leaf of `tree`."""
        if self.whole(slots):
            return tree
        idx = np.array(slots)
        return jax.tree.map(lambda a: a[idx], tree)

    def follower_poses(self, y: FleetState) -> Array:
        """(F, 3) every follower's (x, y, theta), from its plant."""
        return self.scatter(
            [
                (g.slots, jax.vmap(type(g.plant).pose)(g.plant, state))
                for g, state in zip(self.plants, y.plants, strict=True)
            ]
        )

    def velocity_commands(self, ctrl: tuple) -> Array | None:
        """(F, 2) the velocity commands of the followers on velocity plants (NaN elsewhere);
        None if no follower has a velocity plant."""
        wanted = {s for g in self.plants if type(g.plant).input == "velocity" for s in g.slots}
        if not wanted:
            return None
        parts = []
        for g, state in zip(self.controllers, ctrl, strict=True):
            if wanted & set(g.slots):
                cmd = jax.vmap(type(g.controller).velocity_command)(g.controller, state)
                parts.append((g.slots, cmd))
        return self.scatter(parts)

    def follower_velocities(self, y: FleetState, initial: Array | None = None) -> Array:
        """(F, 2) every follower's (v, omega): a torque plant's from its state, a velocity
        plant's is its controller's command (`initial` at t = 0, before the controllers have
        a state)."""
        commands = initial if initial is not None else self.velocity_commands(y.ctrl)
        parts = []
        for g, state in zip(self.plants, y.plants, strict=True):
            if type(g.plant).input == "velocity":
                cmd = self.pick(g.slots, commands)
                parts.append((g.slots, jax.vmap(type(g.plant).velocity)(g.plant, state, cmd)))
            else:
                parts.append((g.slots, jax.vmap(lambda p, s: p.velocity(s, None))(g.plant, state)))
        return self.scatter(parts)

    def wheel_angles(self, y: FleetState, integrated: Array) -> Array:
        """(F, 2) the wheel angles the encoders count: a plant's own (`Plant.wheel_angles`, a
        body whose wheels may slip) where it has them, `integrated` (from the no-slip wheel
        speeds) elsewhere."""
        parts = [
            (g.slots, jax.vmap(type(g.plant).wheel_angles)(g.plant, state))
            for g, state in zip(self.plants, y.plants, strict=True)
            if type(g.plant).has_wheels()
        ]
        if not parts:
            return integrated
        own = self.scatter(parts)
        mask = np.zeros(len(self.followers), bool)
        for slots, _ in parts:
            mask[np.array(slots)] = True
        return jnp.where(mask[:, None], own, integrated)

    def torque_input(self) -> np.ndarray:
        """(F,) bool: the follower's plant takes wheel torques."""
        mask = np.zeros(len(self.followers), bool)
        for g in self.plants:
            mask[np.array(g.slots)] = type(g.plant).input == "torque"
        return mask

    def true_params(self) -> RobotParams:
        """(F,) each follower's true physical parameters for the simulator's oracle: its torque
        plant's (NaN for a body without them)."""
        groups = [(g.slots, g.plant.params) for g in self.plants if hasattr(g.plant, "params")]
        if len(groups) == 1 and self.whole(groups[0][0]):
            return groups[0][1]
        names = RobotParams.__annotations__
        if not groups:
            return RobotParams(**{k: jnp.full(len(self.followers), jnp.nan) for k in names})
        return RobotParams(
            **{k: self.scatter([(s, getattr(p, k)) for s, p in groups]) for k in names}
        )

    # ----------------------------------------------------------------- one evaluation
    def measure(self, t: Array, y: FleetState, initial_velocity: Array | None = None) -> Snapshot:
        """The fleet at `t` as the truth and as each follower's exact sensors and the network
        (eq. 5, no delay) give it."""
        leader_vel = self.leader_motion(t)
        pose = self.follower_poses(y)
        velocity = self.follower_velocities(y, initial_velocity)
        rows = self.leader_rows()
        lead_pose = jnp.concatenate([y.leader_pose[None], pose])[rows]
        lead_vel = jnp.concatenate([leader_vel[None], velocity])[rows]
        poses = self._all(y.leader_pose, pose)
        velocities = self._all(leader_vel, velocity)
        geom = pair_geometry(lead_pose, pose, self.sensor_offset)
        transmitted = jnp.concatenate([lead_pose[:, 2:3], lead_vel], axis=-1)
        attack = self.attacks(t)
        received = received_data(transmitted, attack)  # eq. (5)
        ref, ref_dot = self.reference(t)
        n_f = len(self.followers)
        oracle = Oracle(
            params=self.true_params(), tau_d=self.disturbances(t), transmitted=transmitted
        )
        m = Measurement(
            l=geom.l,
            phi=geom.phi,
            theta=pose[:, 2],
            velocity=velocity,
            d=self.sensor_offset,
            l_d=ref[:, 0],
            psi_d=ref[:, 1],
            l_d_dot=ref_dot[:, 0],
            psi_d_dot=ref_dot[:, 1],
            t=jnp.full((n_f,), t),
            oracle=oracle,
        )
        return Snapshot(leader_vel, poses, velocities, geom, attack, received, m)

    def initial_controller_state(self, y: FleetState, initial_velocity: Array) -> tuple:
        """Controller states at t = 0 from the robots' initial poses and velocities."""
        snap = self.measure(jnp.asarray(0.0), y, initial_velocity)
        m, received = snap.measurement, snap.received
        states = []
        for g in self.controllers:
            pick = self.pick(g.slots, (m, received))
            states.append(jax.vmap(type(g.controller).initial_state)(g.controller, *pick))
        return tuple(states)

    def control(self, y: FleetState, m: Measurement, received: Array):
        """Every group's torques, state derivatives and signals, scattered to follower slots."""
        taus, dots, signals = [], [], []
        for g, state in zip(self.controllers, y.ctrl, strict=True):
            call = jax.vmap(type(g.controller).__call__)
            tau_g, dot_g, sig_g = call(g.controller, state, *self.pick(g.slots, (m, received)))
            taus.append((g.slots, tau_g))
            dots.append(dot_g)
            signals.append((g.slots, sig_g))
        return self.scatter(taus), tuple(dots), self.scatter_tree(signals)

    def plant_rates(self, y: FleetState, tau: Array, tau_d: Array) -> tuple:
        """Each plant group's state derivative under its command: torques or velocities. A
        stepped body (`Plant.stepping` "step" or "host") has none: zero here, its `step` moves
        it between sampling instants (sim/_step.py)."""
        commands = self.velocity_commands(y.ctrl)
        rates = []
        for g, state in zip(self.plants, y.plants, strict=True):
            if type(g.plant).stepping != "rates":
                rates.append(jax.tree.map(jnp.zeros_like, state))
                continue
            cmd = self.pick(g.slots, commands if type(g.plant).input == "velocity" else tau)
            dist = self.pick(g.slots, tau_d)
            rates.append(jax.vmap(type(g.plant).rates)(g.plant, state, cmd, dist))
        return tuple(rates)

    def applied_torque(self, tau: Array, motors: Array | None) -> Array:
        """(F, 2) the torque that reaches the wheels under command `tau` (the motors')."""
        return tau if self.actuators is None else self.actuators.applied(tau, motors)

    def motor_rates(self, tau: Array, motors: Array | None) -> Array | None:
        return None if self.actuators is None else self.actuators.motor_rates(tau, motors)

    def safe_torques(self, t: Array, snap: Snapshot,
                     tau: Array) -> tuple[Array, FilterRecord | None]:  # fmt: skip
        """The controllers' torques `tau` through the safety filter (safety/), which sees the
        fleet of `snap`; and the filter's record (None: no filter)."""
        if self.safety is None or self.safety.filter is None:
            return tau, None
        scene = scene_of(self.safety, t, snap.poses, snap.velocities, self.true_params(),
                         np.array(self.followers), np.array(self.leaders), self.root,
                         time_derivative(self.leader_motion, t))  # fmt: skip
        return filter_torques(self.safety, scene, tau)

    def evaluate(self, t: Array, y: FleetState) -> _Evaluation:
        snap = self.measure(t, y)
        tau, ctrl_dot, sig = self.control(y, snap.measurement, snap.received)
        tau, filtered = self.safe_torques(t, snap, tau)
        derivative = FleetState(
            leader_pose=unicycle_rates(y.leader_pose, snap.leader_velocity),  # eq. (2), prescribed
            plants=self.plant_rates(y, self.applied_torque(tau, y.motors), self.disturbances(t)),
            ctrl=ctrl_dot,
            motors=self.motor_rates(tau, y.motors),
        )
        record = record_of(self, t, snap, sig, tau, snap.received, y.motors, filtered=filtered)
        return _Evaluation(derivative, record)

    def vector_field(self, t: Array, y: FleetState, args=None) -> FleetState:
        return self.evaluate(t, y).derivative

    def record(self, t: Array, y: FleetState, args=None) -> Record:
        return self.evaluate(t, y).record


@eqx.filter_jit  # one program, not some eighty operations each compiled eagerly (seconds)
def initial_fleet_state(loop: ClosedLoop, leader_pose: Array, poses: Array, velocities: Array):
    """FleetState at t = 0: each plant's state from the initial poses and velocities, then each
    controller's own initialisation (alpha_f(0) = alpha(0))."""
    plants = tuple(
        jax.vmap(type(g.plant).initial_state)(g.plant, *loop.pick(g.slots, (poses, velocities)))
        for g in loop.plants
    )
    y = FleetState(leader_pose=leader_pose, plants=plants, ctrl=())
    motors = None if loop.actuators is None else loop.actuators.initial_state(len(loop.followers))
    return FleetState(leader_pose, plants, loop.initial_controller_state(y, velocities), motors)


def restarted_controllers(loop: ClosedLoop, y0: FleetState, velocities: Array) -> FleetState:
    """`y0` with every controller initialised anew under `loop`: a controller's initial state
    reads what its leader transmits at t = 0 (alpha_f(0) = alpha(0) from the received
    velocities), so another attack there gives another initial state (attack/ swaps a loop's
    attack signals after the build)."""
    bare = FleetState(leader_pose=y0.leader_pose, plants=y0.plants, ctrl=())
    ctrl = loop.initial_controller_state(bare, velocities)
    return FleetState(y0.leader_pose, y0.plants, ctrl, y0.motors)
