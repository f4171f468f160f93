"""The step: one event of sampled-data control, cut where a real robot cuts it.

    sense(loop, hw, guards, carry, event)      -> carry, Sensed       what the sensors and the
                                                                       network give each follower
    control(loop, hw, stepping, carry, event, sensed, action)
                                                -> carry, Record       the followers due compute and
                                                                       hold their commands
    advance(loop, hw, stepping, n_sub, carry, dt) -> carry             the bodies move dt under the
                                                                       held commands

`control_step` is the per-robot core of `control` (one follower's controller: its measurement
and received message in, its command, next state and signals out); `control` vmaps it over each
group of followers that share a controller kind. Every driver of sampled-data control runs these
three functions: the compiled `lax.scan` of sim/_sampled.py (every body in JAX), phalanx.env (an
agent's torque in place of one follower's), and the host loop of sim/_host_loop.py (bodies
stepped outside JAX: a physics engine). A detector belongs in `control` (it sees what the
follower sees); the safety filter (safety/) ends `control`: the commands held are filtered.
docs/plugins.md has a worked example of a stepped plant.

Conventions: `carry` is a StepState; an `event` is the tuple (t, dt, due (F,), broadcast,
period, number) of one row of the event table (sim/_sampled.event_table); F is the number of
followers, in `ClosedLoop.followers` order.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import threading
from typing import NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ..control._base import ControllerSignals, FollowerController, Measurement
from ..detect._onboard import (
    Detection,
    DetectionRecord,
    DetectionState,
    detection_step,
    initial_detection,
)
from ..hardware._sensors import Sensors
from ..network._channel import LinkState, Network
from ..robots._kinematics import unicycle_rates
from ..safety._setup import FilterRecord, unfiltered_record
from ._closed_loop import ClosedLoop, FleetState, LinkRecord, Record, Snapshot, record_of
from ._driver import Failure
from ._simulate import ChunkOutput, Guards, diagnose, violations_of
from ._solvers import FIXED_SOLVERS


@dataclasses.dataclass(frozen=True)
class SampledSettings:
    """How a sampled loop steps (static: a change recompiles). The control rate itself is
    `Hardware.control_rate`, an input of the compiled program."""

    plant_step: float = 0.01  # [s] the longest plant step between events
    plant_solver: str = "rk4"  # one of sim/_solvers.FIXED_SOLVERS
    exact_filters: bool = True  # linear controller filters exact; False: all forward Euler
    chunk_events: int = 1024  # events per compiled call (progress, partial results): a fixed
    # number, so runs at other rates share the compiled program

    @property
    def stepping(self) -> Stepping:
        """What the compiled program depends on."""
        return Stepping(self.plant_solver, self.exact_filters)


@dataclasses.dataclass(frozen=True)
class Stepping:
    """The static part of SampledSettings: the plant solver and the controllers' update rule,
    and who steps the bodies that move outside JAX: `advance` itself, through a host callback
    from inside the compiled program ("callback"), or the driver after each compiled call
    ("driver": the host loop, sim/_host_loop.py)."""

    plant_solver: str
    exact_filters: bool
    host_bodies: str = "callback"


class Hardware(eqx.Module):
    """The parts of a built robot that only a sampled loop has (docs/hardware.md)."""

    offsets: tuple[float, ...] = eqx.field(static=True)  # (F,) [s] each follower's phase
    sensors: Sensors | None  # None: exact measurements
    network: Network | None  # None: each packet arrives at once, none is lost
    key: Array  # PRNG key of the run's noise, loss and jitter (from sim.seed)
    control_rate: Array  # [Hz] the one place the rate lives (an input, not a constant: runs
    # at other rates share the compiled program)
    detection: Detection | None = None  # the followers' residuals and detector ([detector])

    @property
    def period(self) -> Array | np.float64:
        """[s] the control period 1 / control_rate. Behind an optimisation barrier: XLA would
        otherwise fold `x / (1 / rate)` into `x * rate`, which rounds differently from
        dividing by the period (and the results would depend on how a formula is written).
        Outside a trace it is a numpy float64, whatever JAX's default precision."""
        rate = self.control_rate
        if isinstance(rate, jax.core.Tracer):
            return jax.lax.optimization_barrier(1.0 / rate)
        return np.float64(1.0) / np.float64(rate)


class StepState(NamedTuple):
    """What a sampled loop carries from one event to the next."""

    y: FleetState  # plants, controller states (as of their last sample), motors
    tau: Array  # (F, 2) the held commands (wheel torques)
    signals: ControllerSignals  # leaves (F, ...): of each follower's last sample
    used: Used  # what each controller used at its last sample
    angles: Array | None  # (F, 2) wheel angles (encoders)
    counts: Array | None  # (F, 2) the encoders' readings at each follower's last sample
    net: LinkState | None
    failed: Array  # bool: a guard was violated at some event
    failed_at: Array  # the event time of the first violation
    y_failed: FleetState  # the state there
    detection: DetectionState | None = None  # each follower's residual filter and detector
    detected: DetectionRecord | None = None  # ... and what they gave at its last sample
    filtered: FilterRecord | None = None  # what the safety filter did at its last sample


class Used(NamedTuple):
    """What each follower's controller used at its last sample (F rows each), for the record."""

    received: Array  # (F, 3) the leader's (theta, v, omega) as received
    attack: Array  # (F, 3) the false data in it
    sent: Array  # (F,) [s] when the data in it was the leader's
    measured: Array  # (F, 5) its measurement, hardware/_sensors.CHANNELS


class Sensed(NamedTuple):
    """What an event's instant gives the followers before they act (F rows each)."""

    measurement: Measurement  # as the sensors return it (noise, quantisation, encoders)
    received: Array  # (F, 3) what the network delivered
    truth: Snapshot  # the fleet's true state there, for the record
    attack: Array  # (F, 3) the false data in `received`
    sent: Array  # (F,) [s] when the data in `received` was the leader's (a replayed packet's:
    # earlier than its sending)


class ControlOutput(NamedTuple):
    """One follower's controller at one sample (`control_step`)."""

    command: Array  # (2,) wheel torques (right, left) [N m], held until the next sample
    state: object  # the controller's state one period later
    signals: ControllerSignals  # what the result records of it


class Bodies(NamedTuple):
    """The state that moves between events."""

    leader_pose: Array
    plants: tuple
    motors: Array | None
    angles: Array | None


def _tree_where(cond: Array, new, old):
    return jax.tree.map(lambda a, b: jnp.where(cond, a, b), new, old)


def rows_where(mask: Array, new, old):
    """Per follower row (leading axis F): `new` where mask, else `old`."""

    def pick(a, b):
        return jnp.where(mask.reshape(-1, *([1] * (a.ndim - 1))), a, b)

    return jax.tree.map(pick, new, old)


# ------------------------------------------------------------------------------------ sense
def sense(loop: ClosedLoop, hw: Hardware, guards: Guards, carry: StepState, ev):
    """The first half of an event: the guards, the packets sent and delivered, the encoders
    read, the sensors' measurement. Returns (carry, Sensed)."""
    t, _, control, broadcast, period, number = ev
    y = carry.y
    snap = loop.measure(t, y)
    m, received = snap.measurement, snap.received
    rows = np.array(loop.followers)  # the guards from the measurement's own truth
    bad = violations_of(snap.geometry.l, snap.poses[rows], snap.velocities[rows], y, guards)
    violated = jnp.any(jnp.stack([jnp.any(v) for v in bad.values()]))
    first = violated & ~carry.failed
    key = jax.random.fold_in(hw.key, number)
    net = carry.net
    attack, sent = snap.attack, jnp.broadcast_to(t, snap.attack.shape[:1])
    if hw.network is not None:
        assert net is not None and m.oracle is not None  # a network carries a link state
        due = broadcast & (period % hw.network.every == 0)
        lengths = link_lengths(loop, snap.poses)
        net = hw.network.send(net, t, due, m.oracle.transmitted, snap.attack,
                              jax.random.fold_in(key, 1), lengths)  # fmt: skip
        net = hw.network.receive(net, t)
        received, attack = net.held, net.held_false
        sent = net.held_stamp
    counts, encoder_velocity = carry.counts, None
    if carry.angles is not None:
        assert hw.sensors is not None and hw.sensors.encoders is not None  # angles: encoders
        assert carry.counts is not None  # encoders read at every sample
        now = hw.sensors.encoders.count(loop.wheel_angles(y, carry.angles))
        encoder_velocity = hw.sensors.encoders.body_velocity(now, carry.counts, hw.period)
        counts = rows_where(control, now, carry.counts)
    if hw.sensors is not None:
        m = hw.sensors.measure(m, jax.random.fold_in(key, 0), encoder_velocity)
    carry = carry._replace(
        counts=counts,
        net=net,
        failed=carry.failed | violated,
        failed_at=jnp.where(first, t, carry.failed_at),
        y_failed=_tree_where(first, y, carry.y_failed),
    )
    return carry, Sensed(m, received, snap, attack, sent)


# ---------------------------------------------------------------------------------- control
def control_step(controller: FollowerController, state, m: Measurement, received: Array,
                 period: Array | float, exact_filters: bool) -> ControlOutput:  # fmt: skip
    """One follower's controller at one sample: its command from the measurement `m` and the
    leader's data as `received`, and its state one control period later with them held
    (`FollowerController.sampled_update`). Shapes are one follower's; vmap it for a group."""
    command, state_dot, signals = controller(state, m, received)
    new = type(controller).sampled_update(controller, state, state_dot, period, exact_filters)
    return ControlOutput(command, new, signals)


def control_all(
    loop: ClosedLoop, hw: Hardware, stepping: Stepping, ctrl: tuple, m: Measurement, received: Array
) -> tuple[Array, tuple, ControllerSignals]:
    """`control_step` of every follower, vmapped per controller group: (commands (F, 2), the
    groups' next states, signals with leaves (F, ...))."""
    commands, states, signals = [], [], []
    for g, state in zip(loop.controllers, ctrl, strict=True):
        step = jax.vmap(control_step, in_axes=(0, 0, 0, 0, None, None))
        m_g, received_g = loop.pick(g.slots, (m, received))
        out = step(g.controller, state, m_g, received_g, hw.period, stepping.exact_filters)
        commands.append((g.slots, out.command))
        states.append(out.state)
        signals.append((g.slots, out.signals))
    return loop.scatter(commands), tuple(states), loop.scatter_tree(signals)


def control(loop: ClosedLoop, hw: Hardware, stepping: Stepping, carry: StepState, ev,
            sensed: Sensed, action=None) -> tuple[StepState, Record]:  # fmt: skip
    """The second part of an event: the followers due compute their commands and hold them,
    their controllers' states advance one period, and the event is recorded. `action` =
    (mask (F,), torques (F, 2)) replaces the masked followers' torques (phalanx.env)."""
    t, _, due, *_ = ev
    y = carry.y
    tau_new, ctrl_new, sig_new = control_all(loop, hw, stepping, y.ctrl, sensed.measurement,
                                             sensed.received)  # fmt: skip
    if action is not None:
        tau_new = rows_where(action[0], action[1], tau_new)
    # the safety filter between the commands and the bodies, seeing the fleet at t
    tau_new, filtered_new = loop.safe_torques(t, sensed.truth, tau_new)
    filtered = carry.filtered
    if filtered_new is not None:
        filtered = rows_where(due, filtered_new, filtered)
    ctrl = tuple(
        rows_where(due[np.array(g.slots)], new, old)
        for g, new, old in zip(loop.controllers, ctrl_new, y.ctrl, strict=True)
    )
    tau = rows_where(due, tau_new, carry.tau)
    signals = rows_where(due, sig_new, carry.signals)
    now = Used(sensed.received, sensed.attack, sensed.sent, measured_channels(sensed.measurement))
    used = rows_where(due, now, carry.used)
    link = None
    if hw.network is not None:
        link = link_record(hw, carry, t, used, sensed.truth.attack,
                           link_lengths(loop, sensed.truth.poses))  # fmt: skip
    measured = None if hw.sensors is None else used.measured
    detection, detected = carry.detection, carry.detected
    if hw.detection is not None:
        assert detection is not None and detected is not None  # a detector carries its state
        new_state, new_record = detection_step(
            hw.detection, detection, now.measured, sensed.received, sensed.sent,
            sensed.measurement.d, jnp.asarray(hw.period),
        )  # fmt: skip
        detection = rows_where(due, new_state, detection)
        detected = rows_where(due, new_record, detected)
    record = record_of(loop, t, sensed.truth, signals, tau, used.received, y.motors, used.attack,
                       measured, link, detected, filtered)  # fmt: skip
    y = FleetState(y.leader_pose, y.plants, ctrl, y.motors)
    carry = carry._replace(y=y, tau=tau, signals=signals, used=used, detection=detection,
                           detected=detected, filtered=filtered)  # fmt: skip
    return carry, record


def measured_channels(m: Measurement) -> Array:
    """(F, 5) a measurement's l, phi, theta, v, omega (hardware/_sensors.CHANNELS)."""
    return jnp.stack([m.l, m.phi, m.theta, m.velocity[:, 0], m.velocity[:, 1]], -1)


def link_lengths(loop: ClosedLoop, poses: Array) -> Array:
    """(F,) [m] how far each follower is from its leader (centre to centre): its link's length."""
    ends = poses[np.array(loop.followers), :2] - poses[np.array(loop.leaders), :2]
    return jnp.sqrt(jnp.sum(ends * ends, -1))


def link_record(hw: Hardware, carry: StepState, t: Array, used: Used, attack: Array,
                lengths: Array | None = None) -> LinkRecord:  # fmt: skip
    """The network's record at `t` (after this event's packets were sent and received);
    `attack` is the false data of eq. (5) on the wire at t; `lengths` the links' (F,) [m]."""
    assert hw.network is not None and carry.net is not None  # a network carries a link state
    net = carry.net
    dos, replay = hw.network.open_windows(t, net.held.shape[0])
    reach = hw.network.reach
    return LinkRecord(
        age=t - used.sent,
        sent=net.n_sent.astype(t.dtype),
        lost=net.n_lost.astype(t.dtype),
        dos=dos.astype(t.dtype),
        replay=replay.astype(t.dtype),
        attack_sent=attack,
        out_of_range=None
        if reach is None or lengths is None
        else (lengths > reach).astype(t.dtype),
    )


# ---------------------------------------------------------------------------------- advance
def _bodies_rates(t: Array, z: Bodies, args) -> Bodies:
    """The bodies under the held commands: eq. (2) for the leader, the plants' rates under the
    applied torques and tau_d(t) (zero for a stepped plant), the motor lags, the wheel speeds."""
    loop, hw, ctrl, tau = args
    y = FleetState(z.leader_pose, z.plants, ctrl, z.motors)
    leader = unicycle_rates(z.leader_pose, loop.leader_motion(t))
    plants = loop.plant_rates(y, loop.applied_torque(tau, z.motors), loop.disturbances(t))
    angles = None
    if z.angles is not None:
        assert hw.sensors is not None and hw.sensors.encoders is not None  # angles: encoders
        angles = hw.sensors.encoders.wheel_speeds(loop.follower_velocities(y))
    return Bodies(leader, plants, loop.motor_rates(tau, z.motors), angles)


def _integrate_bodies(loop, hw, ctrl, tau, z: Bodies, t0, dt, stepping: Stepping, n: int):
    """`n` fixed steps of the plant solver over [t0, t0 + dt] (dt = 0: unchanged)."""
    args = (loop, hw, ctrl, tau)
    return fixed_steps(_bodies_rates, z, t0, dt, args, stepping.plant_solver, n)


def fixed_steps(rates, z, t0, dt, args, solver_name: str, n: int):
    """`n` steps of the fixed-step solver `solver_name` (FIXED_SOLVERS) of dz/dt =
    rates(t, z, args) over [t0, t0 + dt]: the bodies' integration between sampling instants
    (here for the fleet, fleet/_robot.py for one robot)."""
    solver = FIXED_SOLVERS[solver_name]()
    term = diffrax.ODETerm(rates)
    h = dt / n

    def one(k, z):
        t_a = t0 + k * h
        t_b = t_a + h
        state = solver.init(term, t_a, t_b, z, args)
        z_next, *_ = solver.step(term, t_a, t_b, z, args, state, made_jump=False)
        return z_next

    return jax.lax.fori_loop(0, n, one, z) if n > 1 else one(0, z)


def _step_plants(loop: ClosedLoop, y: FleetState, tau: Array, t0: Array, dt: Array) -> tuple:
    """The plant groups whose `stepping` is "step" moved dt by their own step (the command and
    the disturbance held at t0); every other group as it is."""
    out = []
    for g, state in zip(loop.plants, y.plants, strict=True):
        if type(g.plant).stepping != "step":
            out.append(state)
            continue
        velocity = type(g.plant).input == "velocity"
        commands = (
            loop.velocity_commands(y.ctrl) if velocity else loop.applied_torque(tau, y.motors)
        )
        cmd = loop.pick(g.slots, commands)
        dist = loop.pick(g.slots, loop.disturbances(t0))
        step = jax.vmap(type(g.plant).step, in_axes=(0, 0, 0, 0, None))
        out.append(step(g.plant, state, cmd, dist, dt))
    return tuple(out)


def advance(loop: ClosedLoop, hw: Hardware, stepping: Stepping, n_sub: int, carry: StepState,
            ev) -> StepState:  # fmt: skip
    """The last part of an event: the bodies move to the next event, dt later, under the held
    commands: `n_sub` steps of the plant solver for the ODE bodies, a stepped plant by its own
    step, a body stepped on the host by its world through a callback (or, with
    `stepping.host_bodies = "driver"`, not at all: the driver moves it). The torque and the
    wheel disturbance are held over the interval for a host body. A run that has failed stays
    where it failed."""
    t, dt, *_ = ev
    y = carry.y
    dt = jnp.where(carry.failed, 0.0, dt)
    z = Bodies(y.leader_pose, y.plants, y.motors, carry.angles)
    z = _integrate_bodies(loop, hw, y.ctrl, carry.tau, z, t, dt, stepping, n_sub)
    plants = z.plants
    if any(type(g.plant).stepping == "step" for g in loop.plants):
        # a discrete step from the state at t, as a real robot's would be
        plants = _merge_steps(loop, _step_plants(loop, y, carry.tau, t, dt), plants)
    if stepping.host_bodies == "callback" and any(
        type(g.plant).stepping == "host" for g in loop.plants
    ):
        plants = _host_callbacks(loop, y, carry.tau, t, dt, plants)
    return carry._replace(y=FleetState(z.leader_pose, plants, y.ctrl, z.motors), angles=z.angles)


def _host_callbacks(loop: ClosedLoop, y: FleetState, tau: Array, t0: Array, dt: Array,
                    plants: tuple) -> tuple:  # fmt: skip
    """The host-stepped groups moved dt by their worlds, called back from the compiled
    program (a pure function of its inputs: the world takes the state it is given)."""
    out = list(plants)
    for i, g in enumerate(loop.plants):
        if type(g.plant).stepping != "host":
            continue
        state = y.plants[i]
        cmd = loop.pick(g.slots, loop.applied_torque(tau, y.motors))
        dist = loop.pick(g.slots, loop.disturbances(t0))
        wire, kinds = _to_wire((g.plant, state, cmd, dist, dt))
        size = 2 * sum(int(np.size(leaf)) for leaf in jax.tree.leaves(state))
        back = jax.pure_callback(functools.partial(step_on_host, kinds),
                                 jax.ShapeDtypeStruct((size,), jnp.uint32), wire,
                                 vmap_method="sequential")  # fmt: skip
        out[i] = _from_wire(back, state)
    return tuple(out)


# What crosses to the host and back is one uint32 buffer: the float64 bits of every leaf. JAX
# converts a callback's arguments and checks its results in the thread that calls it, where
# float64 is off unless the process enabled it (phalanx scopes it to its own calls), so a
# float64 would arrive as a float32; and each argument costs ~90 us per call (one buffer: 17
# arguments took a MuJoCo run from 0.23 to 1.7 ms per event).
def _to_wire(tree) -> tuple[Array, tuple]:
    """`tree` = (plant, ...)'s leaves as float64 bits in one uint32 buffer, and how to undo it
    on the host: (treedef, (shape, dtype, start, end) per leaf, how many leaves are the
    plant's, how many words they take)."""
    leaves, treedef = jax.tree.flatten(tree)
    sizes = [int(np.size(a)) for a in leaves]
    starts = np.concatenate([[0], np.cumsum(sizes)]).astype(int).tolist()
    shapes = tuple(
        (np.shape(a), np.dtype(jnp.result_type(a)), starts[k], starts[k + 1])
        for k, a in enumerate(leaves)
    )
    flat = jnp.concatenate([jnp.ravel(jnp.asarray(a, jnp.float64)) for a in leaves])
    n_plant = len(jax.tree.leaves(tree[0]))
    kinds = (treedef, shapes, n_plant, 2 * starts[n_plant])  # the plant's words come first
    return jax.lax.bitcast_convert_type(flat, jnp.uint32).reshape(-1), kinds


def _unwire(kinds: tuple, wire: np.ndarray, skip: int = 0):
    """The host side of `_to_wire`: the tree, numpy leaves of their own dtypes (the first
    `skip` leaves left as None: not decoded)."""
    treedef, shapes, *_ = kinds
    flat = np.ascontiguousarray(wire).view(np.float64)
    leaves = [
        None if k < skip else flat[a:b].reshape(shape).astype(dtype, copy=False)
        for k, (shape, dtype, a, b) in enumerate(shapes)
    ]
    return jax.tree.unflatten(treedef, leaves)


def _wire_back(tree) -> np.ndarray:
    """The host's answer: every leaf's float64 bits in one fresh uint32 buffer."""
    flat = np.concatenate([np.asarray(a, np.float64).ravel() for a in jax.tree.leaves(tree)])
    return flat.view(np.uint32).copy()


def _from_wire(wire: Array, like):
    """The JAX side of `_wire_back`: a tree like `like`."""
    flat = jax.lax.bitcast_convert_type(wire.reshape(-1, 2), jnp.float64)
    leaves, treedef = jax.tree.flatten(like)
    out, start = [], 0
    for leaf in leaves:
        n = int(np.size(leaf))
        out.append(flat[start : start + n].reshape(np.shape(leaf)).astype(leaf.dtype))
        start += n
    return jax.tree.unflatten(treedef, out)


# The worlds step on one thread of their own, with a large stack: stepped on the thread XLA
# calls a callback on, MuJoCo crashed the process a few calls later (a segmentation fault in
# XLA's next computation), and on this thread it does not (a small stack is our reading of it,
# not a proof). One thread also serialises the worlds, whose MjData is mutated as they step.
_HOST_STACK = 64 * 1024 * 1024  # [bytes]
_WORLDS_KEPT = 8  # worlds kept per process (one per parameter set of a group)
_host: dict = {}  # "pool": the executor, "worlds": parameter set -> world
_HOST_LOCK = threading.Lock()


def _host_pool() -> concurrent.futures.ThreadPoolExecutor:
    pool = _host.get("pool")
    if pool is None:
        with _HOST_LOCK:
            pool = _host.get("pool")
            if pool is None:
                previous = threading.stack_size(_HOST_STACK)
                try:
                    pool = concurrent.futures.ThreadPoolExecutor(1, "phalanx-host-bodies")
                    pool.submit(lambda: None).result()  # its thread starts with that stack
                finally:
                    threading.stack_size(previous)
                _host["pool"] = pool
    return pool


def step_on_host(kinds: tuple, wire: np.ndarray) -> np.ndarray:
    """A host-stepped group (numpy) moved dt by its world, on the host bodies' thread: the
    world built once per parameter set (a small cache), the command and the disturbance
    (G, 2) held over dt. In and out as one buffer (`_to_wire` of (plant, states, commands,
    disturbance, dt)); the plant's part is only decoded for a parameter set not seen yet."""
    n_plant, plant_words = kinds[2], kinds[3]
    key = (kinds, wire[:plant_words].tobytes())
    worlds = _host.setdefault("worlds", {})
    world = worlds.pop(key, None)
    if world is None:
        plant = _unwire(kinds, wire)[0]
        world = _host_pool().submit(plant.host_world).result()
    worlds[key] = world  # the newest last: the oldest goes first
    while len(worlds) > _WORLDS_KEPT:
        worlds.pop(next(iter(worlds)))
    _, states, commands, disturbance, dt = _unwire(kinds, wire, skip=n_plant)
    new = _host_pool().submit(_step_world, world, states, commands, disturbance, dt).result()
    return _wire_back(new)


def _step_world(world, states, commands, disturbance, dt):
    dt = float(dt)
    n = world.substeps(dt)
    held = np.broadcast_to(np.asarray(disturbance), (max(n, 1), *np.shape(disturbance)))
    return world.step(states, np.asarray(commands), held, dt)


def _merge_steps(loop: ClosedLoop, stepped: tuple, integrated: tuple) -> tuple:
    """The stepped groups' states from `stepped`, the others' from `integrated`."""
    return tuple(
        s if type(g.plant).stepping == "step" else i
        for g, s, i in zip(loop.plants, stepped, integrated, strict=True)
    )


def event(loop: ClosedLoop, hw: Hardware, guards: Guards, stepping: Stepping, n_sub: int,
          carry: StepState, ev, action=None) -> tuple[StepState, Record]:  # fmt: skip
    """One whole event: `sense`, `control`, `advance`; (the carry at the next event, the
    record of this one)."""
    carry, sensed = sense(loop, hw, guards, carry, ev)
    carry, record = control(loop, hw, stepping, carry, ev, sensed, action)
    return advance(loop, hw, stepping, n_sub, carry, ev), record


# --------------------------------------------------------------------------- start and end
def initial_state(loop: ClosedLoop, hw: Hardware, y0: FleetState) -> StepState:
    """The carry at t = 0: the initial state, no torque yet, every receiver holding the
    leader's initial packet, the encoders read as if each wheel had turned at its initial speed
    for one period."""
    snap = loop.measure(jnp.asarray(0.0), y0)
    m = snap.measurement
    n_f = len(loop.followers)
    signals = jax.tree.map(
        lambda a: jnp.full((n_f, *a.shape), jnp.nan),
        ControllerSignals.of(jnp.zeros(()), jnp.zeros(())),
    )
    angles = counts = None
    if hw.sensors is not None and hw.sensors.encoders is not None:
        enc = hw.sensors.encoders
        angles = jnp.zeros((n_f, 2))
        counts = enc.count(-enc.wheel_speeds(m.velocity) * hw.period)
    assert m.oracle is not None  # the loop's own measurement carries the truth
    net = None if hw.network is None else hw.network.initial_state(m.oracle.transmitted)
    attack = snap.attack if net is None else net.held_false
    used = Used(snap.received, attack, jnp.zeros(n_f), measured_channels(m))
    detection = detected = None
    if hw.detection is not None:
        detection, detected = initial_detection(hw.detection, n_f)
    filtered = None
    if loop.safety is not None and loop.safety.filter is not None:
        filtered = unfiltered_record(jnp.zeros((n_f, 2)))
    return StepState(
        y=y0,
        tau=jnp.zeros((n_f, 2)),
        signals=signals,
        used=used,
        angles=angles,
        counts=counts,
        net=net,
        failed=jnp.asarray(False),
        failed_at=jnp.asarray(jnp.inf),
        y_failed=y0,
        detection=detection,
        detected=detected,
        filtered=filtered,
    )


def failure_of(loop: ClosedLoop, carry: StepState, guards: Guards) -> Failure:
    """Who failed, what and when, in a carry whose guards were violated."""
    t = float(carry.failed_at)
    probe = ChunkOutput(None, carry.y_failed, np.asarray(t), np.asarray(False),
                        np.asarray(False), np.asarray(True), 0, 0)  # fmt: skip
    return diagnose(loop, probe, t, guards)
