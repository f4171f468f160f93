"""One robot's own step, for a robot that runs in a process of its own (the fleet).

sim/_step.py's `sense`, `control` and `advance` cut to one follower: its sensors read its own
body and the leader's pose as the world shows it, its controller (`control_step`, the same
function the fleet-wide step vmaps) takes the leader's data as the network delivered it, and
its body moves one event interval under the held command, by the same fixed-step diffrax
solver and number of steps. The root leader's part moves its pose under its velocity profile
(eq. 2). Each robot's arithmetic is the fleet-wide step's for its row, so a lockstep fleet run
without an attacker is the in-process sampled run (tests/fleet/test_fleet.py).

The parts are picked out of a BuiltScenario: a controller or plant group's leaves have a
leading axis over the group (sim/_closed_loop.py), the hardware's over the followers.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .._disturbances import Disturbances
from ..control._base import ControllerSignals, FollowerController, Measurement, Oracle
from ..formation._geometry import pair_geometry, wrap_angle
from ..formation._reference import FormationReference
from ..hardware._actuators import Actuators
from ..hardware._sensors import Sensors
from ..plants._base import Plant
from ..robots._dynamics import RobotParams
from ..robots._kinematics import unicycle_rates
from ..robots._leader import VelocityProfile
from ..scenario._build import BuiltScenario
from ..sim._packing import Layout
from ..sim._step import control_step, fixed_steps, initial_state


def _row(tree, i: int):
    """Row i of every leaf (the leading axis dropped)."""
    return jax.tree.map(lambda a: a[i], tree)


def _rows(tree, i: int):
    """Row i of every leaf, as a one-row axis."""
    return jax.tree.map(lambda a: a[i : i + 1], tree)


class FollowerPart(eqx.Module):
    """What one follower's computer and body are: picked out of the fleet's built scenario."""

    slot: int = eqx.field(static=True)  # its position in ClosedLoop.followers
    n_followers: int = eqx.field(static=True)
    torque_input: bool = eqx.field(static=True)  # its plant takes wheel torques
    plant_stepping: str = eqx.field(static=True)  # Plant.stepping: "rates", "step" or "host"
    plant_solver: str = eqx.field(static=True)
    exact_filters: bool = eqx.field(static=True)
    n_sub: int = eqx.field(static=True)  # plant solver steps per event interval
    controller: FollowerController  # one follower's (no leading axis)
    plant: Plant
    params: RobotParams  # the true parameters (the simulator's oracle)
    sensor_offset: Array  # () d_j
    reference: FormationReference  # the fleet's: its row is taken
    disturbances: Disturbances
    actuators: Actuators | None  # one row (leaves (1,))
    sensors: Sensors | None  # one row
    key: Array  # the run's noise key (sim.seed)
    period: Array  # [s]


class LeaderPart(eqx.Module):
    """The root leader: a unicycle under its prescribed velocities (eq. 2)."""

    plant_solver: str = eqx.field(static=True)
    n_sub: int = eqx.field(static=True)
    motion: VelocityProfile


class FollowerState(NamedTuple):
    """What a follower carries from one event to the next."""

    plant: Any  # its body
    ctrl: Any  # its controller (as of its last sample)
    motors: Array | None  # (2,) the lagged wheel torques
    angles: Array | None  # (2,) wheel angles (encoders)
    counts: Array | None  # (2,) the encoders' readings at its last sample
    tau: Array  # (2,) the held command
    signals: ControllerSignals  # of its last sample
    held: Array  # (3,) the last valid leader data it received
    held_sent: Array  # () [s] when that data was the leader's
    used: Array  # (3,) the leader data its controller used at its last sample
    used_sent: Array  # ()
    measured: Array  # (5,) its measurement at its last sample


class Row(NamedTuple):
    """A follower's part of the recorded sample (sim/_closed_loop.Record), at one event."""

    l: Array
    phi: Array
    psi: Array
    l_d: Array
    psi_d: Array
    e1: Array
    e2: Array
    controller: ControllerSignals
    tau: Array
    tau_d: Array
    received: Array
    used_sent: Array
    tau_applied: Array | None
    measured: Array | None
    alarms: Array  # (4,) bool: the guards distance, speed, position, finite (sim/_simulate)


class Truth(NamedTuple):
    """A robot's true pose and velocity, which the world shows the robots that sense it."""

    pose: Any  # (3,) a JAX array in the step, numpy on the host
    velocity: Any  # (2,)


def follower_part(built: BuiltScenario, slot: int) -> tuple[FollowerPart, FollowerState]:
    """Follower `slot`'s part of a built sampled-data scenario and its state at t = 0."""
    loop, hw, sampled = built.loop, built.hardware, built.sampled
    assert hw is not None and sampled is not None  # the fleet needs sim.control_rate
    from ..sim._sampled import run_event_table, substeps

    n_sub = substeps(run_event_table(loop, hw, built.t_final, built.sample_rate), sampled, loop)
    (gp, ip), = [(g, g.slots.index(slot)) for g in loop.plants if slot in g.slots]  # fmt: skip
    (gc, ic), = [(g, g.slots.index(slot)) for g in loop.controllers if slot in g.slots]  # fmt: skip
    plant = _row(gp.plant, ip)
    sensors = None if hw.sensors is None else _rows(hw.sensors, slot)
    part = FollowerPart(
        slot=slot,
        n_followers=len(loop.followers),
        torque_input=type(plant).input == "torque",
        plant_stepping=type(plant).stepping,
        plant_solver=sampled.plant_solver,
        exact_filters=sampled.exact_filters,
        n_sub=n_sub,
        controller=_row(gc.controller, ic),
        plant=plant,
        params=_row(loop.true_params(), slot),
        sensor_offset=loop.sensor_offset[slot],
        reference=loop.reference,
        disturbances=loop.disturbances,
        actuators=None if loop.actuators is None else _rows(loop.actuators, slot),
        sensors=sensors,
        key=hw.key,
        period=jnp.asarray(hw.period),
    )
    start = initial_state(loop, hw, built.y0)  # its own rows of the fleet's start
    gi = loop.plants.index(gp)
    ci = loop.controllers.index(gc)
    state = FollowerState(
        plant=_row(built.y0.plants[gi], ip),
        ctrl=_row(built.y0.ctrl[ci], ic),
        motors=None if built.y0.motors is None else built.y0.motors[slot],
        angles=None if start.angles is None else start.angles[slot],
        counts=None if start.counts is None else start.counts[slot],
        tau=start.tau[slot],
        signals=_row(start.signals, slot),
        held=start.used.received[slot],
        held_sent=start.used.sent[slot],
        used=start.used.received[slot],
        used_sent=start.used.sent[slot],
        measured=start.used.measured[slot],
    )
    return part, jax.tree.map(jnp.asarray, state)


def leader_part(built: BuiltScenario) -> tuple[LeaderPart, Array]:
    """The root leader's part and its pose at t = 0."""
    assert built.sampled is not None and built.hardware is not None
    from ..sim._sampled import run_event_table, substeps

    loop = built.loop
    events = run_event_table(loop, built.hardware, built.t_final, built.sample_rate)
    n_sub = substeps(events, built.sampled, loop)
    return LeaderPart(built.sampled.plant_solver, n_sub, loop.leader_motion), built.y0.leader_pose


# ------------------------------------------------------------------------------ the follower
def _velocity(part: FollowerPart, plant_state, ctrl) -> Array:
    """(2,) its (v, omega): a torque plant's from its state, a velocity plant's its command."""
    if part.torque_input:
        return part.plant.velocity(plant_state, None)
    command = type(part.controller).velocity_command(part.controller, ctrl)
    return type(part.plant).velocity(part.plant, plant_state, command)


def _measurement(part: FollowerPart, t: Array, pose: Array, velocity: Array,
                 lead: Truth) -> tuple[Measurement, Any]:  # fmt: skip
    """Exact sensors (one-row leaves) and the true geometry of eq. (1), as ClosedLoop.measure
    gives its row."""
    geom = pair_geometry(lead.pose[None], pose[None], part.sensor_offset[None])
    ref, ref_dot = part.reference(t)
    s = part.slot
    transmitted = jnp.concatenate([lead.pose[2:3], lead.velocity])
    oracle = Oracle(
        params=jax.tree.map(lambda a: a[None], part.params),
        tau_d=part.disturbances(t)[s : s + 1],
        transmitted=transmitted[None],
    )
    m = Measurement(
        l=geom.l,
        phi=geom.phi,
        theta=pose[None, 2],
        velocity=velocity[None],
        d=part.sensor_offset[None],
        l_d=ref[s : s + 1, 0],
        psi_d=ref[s : s + 1, 1],
        l_d_dot=ref_dot[s : s + 1, 0],
        psi_d_dot=ref_dot[s : s + 1, 1],
        t=jnp.full((1,), t),
        oracle=oracle,
    )
    return m, geom


def _applied(part: FollowerPart, tau: Array, motors: Array | None) -> Array:
    if part.actuators is None:
        return tau
    return part.actuators.applied(tau[None], None if motors is None else motors[None])[0]


class _Body(NamedTuple):
    plant: Any
    motors: Array | None
    angles: Array | None


def _body_rates(t, z: _Body, args) -> _Body:
    """`sim/_step._bodies_rates` for one follower."""
    part, ctrl, tau = args
    applied = _applied(part, tau, z.motors)
    if part.plant_stepping == "rates":
        command = (
            applied if part.torque_input
            else type(part.controller).velocity_command(part.controller, ctrl)
        )  # fmt: skip
        dist = part.disturbances(t)[part.slot]
        d_plant = type(part.plant).rates(part.plant, z.plant, command, dist)
    else:
        d_plant = jax.tree.map(jnp.zeros_like, z.plant)
    d_motors = None
    if part.actuators is not None and z.motors is not None:
        rates = part.actuators.motor_rates(tau[None], z.motors[None])
        d_motors = None if rates is None else rates[0]
    d_angles = None
    if z.angles is not None:
        assert part.sensors is not None and part.sensors.encoders is not None
        velocity = _velocity(part, z.plant, ctrl)
        d_angles = part.sensors.encoders.wheel_speeds(velocity[None])[0]
    return _Body(d_plant, d_motors, d_angles)


def first_controller_state(part: FollowerPart, lead: Truth, received: Array, pose: Array,
                           velocity: Array) -> Any:  # fmt: skip
    """The controller's state at t = 0 from exact sensors and the first leader data it
    receives (ClosedLoop.initial_controller_state's row: alpha_f(0) = alpha(0))."""
    m, _ = _measurement(part, jnp.asarray(0.0), pose, velocity, lead)
    return type(part.controller).initial_state(part.controller, _row(m, 0), received)


def follower_event(part: FollowerPart, s: FollowerState, t: Array, dt: Array, due: Array,
                   number: Array, lead: Truth, fresh: Array, data: Array, sent: Array,
                   guards) -> tuple[FollowerState, Row, Truth]:  # fmt: skip
    """One event of the table for one follower: what the network delivered (`fresh` data,
    else the last valid data is held), its sensors, its controller if it is `due`, its row of
    the record at t, then its body `dt` later (a host-stepped body: its driver moves it).
    Returns (its state at the next event, its row at t, its truth at the next event)."""
    held = jnp.where(fresh, data, s.held)
    held_sent = jnp.where(fresh, sent, s.held_sent)
    pose = type(part.plant).pose(part.plant, s.plant)
    velocity = _velocity(part, s.plant, s.ctrl)
    exact, geom = _measurement(part, t, pose, velocity, lead)
    m, counts = exact, s.counts
    encoder_velocity = None
    if s.angles is not None:
        assert part.sensors is not None and part.sensors.encoders is not None
        assert s.counts is not None  # encoders are read at every sample
        enc = part.sensors.encoders
        own = type(part.plant).wheel_angles(part.plant, s.plant)
        angles = own if type(part.plant).has_wheels() else s.angles
        now = enc.count(angles[None])
        encoder_velocity = enc.body_velocity(now, s.counts[None], part.period)
        counts = jnp.where(due, now[0], s.counts)
    if part.sensors is not None:
        key = jax.random.fold_in(jax.random.fold_in(part.key, number), 0)
        m = part.sensors.measure(m, key, encoder_velocity, row=(part.slot, part.n_followers))
    out = control_step(part.controller, s.ctrl, _row(m, 0), held, part.period, part.exact_filters)
    pick = lambda new, old: jax.tree.map(lambda a, b: jnp.where(due, a, b), new, old)  # noqa: E731
    tau = pick(out.command, s.tau)
    ctrl = pick(out.state, s.ctrl)
    signals = pick(out.signals, s.signals)
    measured_now = jnp.stack([m.l[0], m.phi[0], m.theta[0], m.velocity[0, 0], m.velocity[0, 1]])
    used, used_sent, measured = pick((held, held_sent, measured_now),
                                     (s.used, s.used_sent, s.measured))  # fmt: skip
    row = _row_at(part, t, geom, exact, signals, tau, used, used_sent, s.motors, measured,
                  _alarms(geom.l[0], pose, velocity, s, guards))  # fmt: skip
    body = _Body(s.plant, s.motors, s.angles)
    body = fixed_steps(_body_rates, body, t, dt, (part, ctrl, tau), part.plant_solver, part.n_sub)
    plant = body.plant
    if part.plant_stepping == "step":  # a discrete step from the state at t
        command = _applied(part, tau, s.motors)
        dist = part.disturbances(t)[part.slot]
        plant = type(part.plant).step(part.plant, s.plant, command, dist, dt)
    elif part.plant_stepping == "host":
        plant = s.plant  # moved by the driver (`FollowerPart` cannot: it is not JAX)
    new = FollowerState(plant, ctrl, body.motors, body.angles, counts, tau, signals, held,
                        held_sent, used, used_sent, measured)  # fmt: skip
    truth = Truth(type(part.plant).pose(part.plant, plant), _velocity(part, plant, ctrl))
    return new, row, truth


def _alarms(l: Array, pose: Array, velocity: Array, s: FollowerState, guards) -> Array:
    """The guards of sim/_simulate.violations_of on this follower (its body, controller and
    motors: what the fleet-wide guard calls the state)."""
    leaves = jax.tree.leaves((s.plant, s.ctrl, s.motors))
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in leaves]))
    return jnp.stack([
        l < guards.min_distance,
        jnp.any(jnp.abs(velocity) > guards.max_speed),
        jnp.any(jnp.abs(pose[:2]) > guards.max_position),
        ~finite,
    ])  # fmt: skip


def _row_at(part: FollowerPart, t, geom, exact: Measurement, signals, tau, used, used_sent,
            motors, measured, alarms) -> Row:  # fmt: skip
    """sim/_closed_loop.record_of's row of this follower."""
    tau_d = part.disturbances(t)[part.slot]
    applied = None if part.actuators is None else _applied(part, tau, motors)
    if not part.torque_input:
        tau, tau_d = jnp.full(2, jnp.nan), jnp.full(2, jnp.nan)
        applied = None if applied is None else jnp.full(2, jnp.nan)
    return Row(
        l=geom.l[0],
        phi=geom.phi[0],
        psi=geom.psi[0],
        l_d=exact.l_d[0],
        psi_d=exact.psi_d[0],
        e1=geom.l[0] - exact.l_d[0],
        e2=wrap_angle(geom.psi[0] - exact.psi_d[0]),
        controller=signals,
        tau=tau,
        tau_d=tau_d,
        received=used,
        used_sent=used_sent,
        tau_applied=applied,
        measured=None if part.sensors is None else measured,
        alarms=alarms,
    )


# -------------------------------------------------------------------------------- the leader
def _leader_rates(t, pose, motion: VelocityProfile):
    return unicycle_rates(pose, motion(t))


def leader_event(part: LeaderPart, pose: Array, t: Array, dt: Array, t_next: Array
                 ) -> tuple[Array, Truth]:  # fmt: skip
    """The root leader `dt` after the event at `t`: (its pose, its truth at the next event's
    time `t_next`, which the table gives: t + dt may round otherwise, and the step into a
    jump ends a float before it)."""
    new = fixed_steps(_leader_rates, pose, t, dt, part.motion, part.plant_solver, part.n_sub)
    return new, Truth(new, part.motion(t_next))


def leader_truth(part: LeaderPart, pose: Array, t: Array) -> Truth:
    return Truth(pose, part.motion(t))


def transmitted(truth: Truth) -> np.ndarray:
    """(3,) what a leader sends its followers: its (theta, v, omega) (eq. 5, before attack)."""
    return np.array([truth.pose[2], truth.velocity[0], truth.velocity[1]], np.float64)


# ------------------------------------------------------------- compiled calls on flat buffers
# A call on the engine's pytrees costs microseconds per leaf, and a follower's state and part
# have hundreds (the RBF weights): the part is compiled in as constants, and the state, the
# event's inputs and its outputs each cross as a few flat buffers (sim/_packing.py).
_INPUT_FLOATS = 11  # t, dt, sent, the leader's pose (3) and velocity (2), the data (3)


def _inputs(t, dt, sent, lead: Truth, data) -> np.ndarray:
    out = np.empty(_INPUT_FLOATS)
    out[0], out[1], out[2] = t, dt, sent
    out[3:6], out[6:8], out[8:11] = lead.pose, lead.velocity, data
    return out


def row_fields(row: Row) -> dict[str, bytes | None]:
    """A follower's row as named float64 buffers (what its process sends the orchestrator)."""
    out: dict[str, bytes | None] = {}
    for name, value in row._asdict().items():
        if name == "controller":
            for signal, v in value._asdict().items():
                out[f"controller.{signal}"] = np.asarray(v, np.float64).tobytes()
        else:
            out[name] = None if value is None else np.asarray(value, np.float64).tobytes()
    return out


def row_of(fields: dict[str, bytes | None]) -> Row:
    """`row_fields` undone (a scalar is a buffer of one number)."""

    def value(data: bytes | None):
        if data is None:
            return None
        a = np.frombuffer(data, np.float64)
        return a.reshape(()) if a.size == 1 else a

    signals = ControllerSignals(**{k: value(fields[f"controller.{k}"])
                                   for k in ControllerSignals._fields})  # fmt: skip
    names = [n for n in Row._fields if n != "controller"]
    return Row(controller=signals, **{n: value(fields[n]) for n in names})


def row_layout(part: FollowerPart, state: FollowerState, guards) -> Layout:
    """The layout of a follower's row of the record (what its process sends at an output
    time, and how the orchestrator reads it)."""
    with jax.enable_x64(True):
        row = jax.eval_shape(
            lambda s: _event_row(part, s, guards),
            state,
        )
    return Layout(jax.tree.map(lambda a: np.zeros(a.shape, a.dtype), row))


def _event_row(part: FollowerPart, s: FollowerState, guards) -> Row:
    inputs = _unpacked(np.zeros(_INPUT_FLOATS), np.zeros(3, np.int64))
    return follower_event(part, s, *inputs, guards)[1]  # type: ignore[call-arg]


class FollowerProgram:
    """A follower's `follower_event` as one compiled call: `event` takes the event's inputs
    and returns its row's buffers and its truth at the next event; the state stays here."""

    def __init__(self, part: FollowerPart, state: FollowerState, guards) -> None:
        self.part = part
        self.layout = Layout(state)
        self.buffers = tuple(np.asarray(b) for b in self.layout.pack(state))
        # the part's arrays are arguments, not constants, which XLA would fold into the
        # arithmetic (x / period as x * rate): the run would round otherwise than the fleet's
        dynamic, static = eqx.partition((part, guards), eqx.is_array)
        model_layout = Layout(dynamic)
        self.model = tuple(np.asarray(b) for b in model_layout.pack(dynamic))
        self.row_layout = row_layout(part, state, guards)
        layout, rows = self.layout, self.row_layout

        def event(model, buffers, floats, ints):
            part, guards = eqx.combine(model_layout.unpack(model), static)
            s = layout.unpack(buffers)
            inputs = _unpacked(floats, ints)
            new, row, truth = follower_event(part, s, *inputs, guards)
            # a host body's inputs over the interval, held (sim/_host_loop._act): the torque
            # reaching its wheels (the motors at the interval's start), the disturbance at t
            wheels = jnp.concatenate([_applied(part, new.tau, s.motors),
                                      part.disturbances(inputs[0])[part.slot]])  # fmt: skip
            return layout.pack(new), rows.pack(row), jnp.concatenate(truth), wheels

        def truth_of(model, buffers):
            part, _ = eqx.combine(model_layout.unpack(model), static)
            s = layout.unpack(buffers)
            pose = type(part.plant).pose(part.plant, s.plant)
            return jnp.concatenate([pose, _velocity(part, s.plant, s.ctrl)])

        def with_plant(buffers, plant):
            return layout.pack(layout.unpack(buffers)._replace(plant=plant))

        def first(model, buffers, floats):
            part, _ = eqx.combine(model_layout.unpack(model), static)
            s = layout.unpack(buffers)
            lead = Truth(floats[3:6], floats[6:8])
            pose = type(part.plant).pose(part.plant, s.plant)
            velocity = (  # a velocity plant's: the scenario's (it has no controller yet)
                part.plant.velocity(s.plant, None) if part.torque_input else floats[11:13]
            )
            ctrl = first_controller_state(part, lead, floats[8:11], pose, velocity)
            return layout.pack(s._replace(ctrl=ctrl))

        # compiled now (from the persistent cache, where it has them): a robot is ready to
        # step when it says so, and its first event is not its slowest
        floats, ints = np.zeros(_INPUT_FLOATS), np.zeros(3, np.int64)
        with jax.enable_x64(True):
            self._event = jax.jit(event).lower(self.model, self.buffers, floats, ints).compile()
            self._first = jax.jit(first).lower(self.model, self.buffers, np.zeros(13)).compile()
            self._truth = jax.jit(truth_of).lower(self.model, self.buffers).compile()
        # a body stepped outside JAX (MuJoCo): its own world of one robot, moved after each
        # compiled event as sim/_host_loop moves a group's (the fleet model's robots do not
        # touch one another, so one robot's world is its row of the group's)
        self.world = part.plant.host_world() if part.plant_stepping == "host" else None
        if self.world is not None:
            plant = state.plant
            with jax.enable_x64(True):
                self._with_plant = jax.jit(with_plant).lower(self.buffers, plant).compile()

    def truth(self) -> np.ndarray:
        """(5,) its pose and velocity now."""
        with jax.enable_x64(True):
            return np.asarray(self._truth(self.model, self.buffers))

    def start(self, lead: Truth, data: np.ndarray, velocity: np.ndarray) -> None:
        """Its controller's state at t = 0, from the first leader data it received."""
        floats = np.concatenate([_inputs(0.0, 0.0, 0.0, lead, data), velocity])
        with jax.enable_x64(True):
            self.buffers = tuple(
                np.asarray(b) for b in self._first(self.model, self.buffers, floats)
            )

    def event(self, t: float, dt: float, due: bool, number: int, lead: Truth, fresh: bool,
              data: np.ndarray, sent: float) -> tuple[tuple, np.ndarray]:  # fmt: skip
        """One event: (its row's buffers at t, its truth (5,) at the next event)."""
        floats = _inputs(t, dt, sent, lead, data)
        ints = np.array([due, number, fresh], np.int64)
        with jax.enable_x64(True):
            buffers, row, truth, wheels = self._event(self.model, self.buffers, floats, ints)
        self.buffers = tuple(np.asarray(b) for b in buffers)
        if self.world is not None and dt > 0.0:
            self._step_world(np.asarray(wheels), dt)
            truth = self.truth()
        return tuple(np.asarray(b) for b in row), np.asarray(truth)

    def _step_world(self, wheels: np.ndarray, dt: float) -> None:
        """The host body moved dt under the held torque (wheels[:2]) and disturbance
        (wheels[2:]), as a group of one (a leading robot axis of 1)."""
        assert self.world is not None
        plant = jax.tree.map(lambda a: np.asarray(a)[None], self.state().plant)
        held = np.broadcast_to(wheels[2:], (max(1, self.world.substeps(dt)), 1, 2))
        new = self.world.step(plant, wheels[None, :2], held, dt)
        new = jax.tree.map(lambda a: np.asarray(a)[0], new)
        with jax.enable_x64(True):
            self.buffers = tuple(np.asarray(b) for b in self._with_plant(self.buffers, new))

    def state(self) -> FollowerState:
        return self.layout.unpack(self.buffers)


def time_program(signal) -> Any:
    """`signal(t)` as one compiled call of a float64 time, returning numpy (an eager
    evaluation costs milliseconds). The attacker's false data and the record of what it sent
    are both this program, so they round alike."""
    with jax.enable_x64(True):
        compiled = jax.jit(lambda t: signal(t)).lower(np.float64(0.0)).compile()

    def at(t: float) -> np.ndarray:
        with jax.enable_x64(True):
            return np.asarray(compiled(np.float64(t)))

    return at


def _unpacked(floats, ints) -> tuple[Any, ...]:
    t, dt, sent = floats[0], floats[1], floats[2]
    lead = Truth(floats[3:6], floats[6:8])
    return t, dt, ints[0].astype(bool), ints[1], lead, ints[2].astype(bool), floats[8:11], sent


class LeaderProgram:
    """The root leader's event as one compiled call."""

    def __init__(self, part: LeaderPart, pose: Array) -> None:
        self.part, self.pose = part, np.asarray(pose)

        def event(pose, floats):
            new, truth = leader_event(part, pose, floats[0], floats[1], floats[2])
            return new, jnp.concatenate(truth)

        with jax.enable_x64(True):
            self._event = jax.jit(event).lower(self.pose, np.zeros(3)).compile()
            truth = jax.jit(lambda pose, t: jnp.concatenate(leader_truth(part, pose, t)))
            self._truth = truth.lower(self.pose, np.float64(0.0)).compile()

    def truth(self, t: float) -> np.ndarray:
        with jax.enable_x64(True):
            return np.asarray(self._truth(self.pose, np.float64(t)))

    def event(self, t: float, dt: float, t_next: float) -> np.ndarray:
        """The leader moved to the next event; its truth (5,) there."""
        with jax.enable_x64(True):
            pose, truth = self._event(self.pose, np.array([t, dt, t_next]))
        self.pose = np.asarray(pose)
        return np.asarray(truth)
