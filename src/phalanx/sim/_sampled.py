"""Sampled-data control: each follower's controller runs on a computer at a fixed rate.

At a follower's sample instants t_k (k / control_rate plus its phase offset) the controller
reads its sensors (hardware/_sensors.py) and what the network delivered (network/_channel.py),
computes a torque that is held (zero-order hold) until its next sample, and advances its own
states (DSC filter, a_hat, RBF weights, theta_r) by one period: forward Euler, the linear
filters exactly under the held input (FollowerController.sampled_update). Between the
instants only the bodies move: the leader's pose, the followers' plants, the motor lags and
the wheel angles, 25 numbers for the paper's five robots instead of 5,875, integrated by a
fixed-step diffrax solver (`plant_substeps` steps per interval; no step crosses an instant).

The whole run is one event table (host side, `event_table`): every sample instant of every
follower, every output time and every packet broadcast, in time order. One compiled
`lax.scan` runs a chunk of events; the host chains chunks (progress, Ctrl-C, the samples
computed so far) as the continuous engine does. Guards are checked at every event; a run that
fails keeps its samples up to the failure, and `Trajectory.failure` says who, what and when.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .._errors import RunInterrupted
from ..control._base import ControllerSignals, Measurement
from ..formation._geometry import wrap_angle
from ..hardware._sensors import Sensors
from ..network._channel import LinkState, Network
from ..robots._kinematics import unicycle_rates
from ._closed_loop import ClosedLoop, FleetState, Record
from ._simulate import (
    ChunkOutput,
    Failure,
    Guards,
    Trajectory,
    _diagnose,
    _interrupts_noted,
    failed_at_start,
    sample_times,
    violations_of,
)
from ._solvers import FIXED_SOLVERS

TIME_TOLERANCE = 1e-9  # [s] instants closer than this are one event


@dataclasses.dataclass(frozen=True)
class SampledSettings:
    """How the sampled loop runs (static: a change recompiles)."""

    control_rate: float  # [Hz]
    plant_step: float = 0.01  # [s] the longest plant step between events
    plant_solver: str = "rk4"  # one of sim/_solvers.FIXED_SOLVERS
    exact_filters: bool = True  # linear controller filters exact; False: all forward Euler
    chunk_events: int = 1024  # events per compiled call (progress, partial results): a fixed
    # number, so runs at other rates share the compiled program

    @property
    def period(self) -> float:
        return 1.0 / self.control_rate

    @property
    def stepping(self) -> Stepping:
        """What the compiled program depends on (the rate and the period are its inputs, so
        runs at other rates share it)."""
        return Stepping(self.plant_solver, self.exact_filters)


@dataclasses.dataclass(frozen=True)
class Stepping:
    """The static part of SampledSettings: the plant solver and the controllers' update rule."""

    plant_solver: str
    exact_filters: bool


class Hardware(eqx.Module):
    """The parts of a built robot that only a sampled loop has (docs/hardware.md)."""

    offsets: tuple[float, ...] = eqx.field(static=True)  # (F,) [s] each follower's phase
    sensors: Sensors | None  # None: exact measurements
    network: Network | None  # None: each packet arrives at once, none is lost
    key: Array  # PRNG key of the run's noise, loss and jitter (from sim.seed)
    period: Array  # [s] the control period 1/control_rate (an input, not a constant)


class Events(NamedTuple):
    """The event table, one row per instant (numpy on the host, arrays in the scan)."""

    time: np.ndarray  # (E,)
    step: np.ndarray  # (E,) time to the next event (0 for the last, and for padding)
    control: np.ndarray  # (E, F) bool: the follower samples here
    broadcast: np.ndarray  # (E,) bool: a control period starts (leaders broadcast)
    record: np.ndarray  # (E,) bool: an output time
    period: np.ndarray  # (E,) int: the control period the event is in
    number: np.ndarray  # (E,) int: the event's number (its noise)


def event_table(
    t_final: float,
    control_rate: float,
    offsets: tuple[float, ...],
    output_rate: float,
    jumps: np.ndarray | None = None,
) -> Events:
    """Every event of a run over [0, t_final], in time order. The output times are those of the
    continuous engine (`sample_times`), so the two engines' results share their time axis.
    `jumps` (the vector field's discontinuities) are events too, and the step into one ends a
    float before it, as the continuous engine's chunks do (`plan_chunks`): no step of the plant
    solver evaluates a signal on both sides of a jump."""
    n_f = len(offsets)
    n_periods = int(np.floor(t_final * control_rate + 1e-9)) + 1
    starts = np.arange(n_periods) / control_rate
    outputs = sample_times(t_final, output_rate)
    # kind -3: a jump, -2: an output, -1: a period's start, j >= 0: follower j samples
    times, kinds = [outputs], [np.full(len(outputs), -2)]
    inner = np.zeros(0) if jumps is None else jumps[(jumps > 0.0) & (jumps < t_final)]
    times.append(inner)
    kinds.append(np.full(len(inner), -3))
    times.append(starts)
    kinds.append(np.full(n_periods, -1))
    for j, off in enumerate(offsets):
        times.append(starts + off)
        kinds.append(np.full(n_periods, j))
    t_all, kind = np.concatenate(times), np.concatenate(kinds)
    keep = t_all <= t_final + TIME_TOLERANCE
    t_all, kind = t_all[keep], kind[keep]
    order = np.lexsort((kind, t_all))  # outputs first among equal times: their time is kept
    t_all, kind = t_all[order], kind[order]
    new = np.concatenate([[True], np.diff(t_all) > TIME_TOLERANCE])
    group = np.cumsum(new) - 1
    n_e = int(group[-1]) + 1
    time = t_all[new]
    control = np.zeros((n_e, n_f), bool)
    for j in range(n_f):
        control[group[kind == j], j] = True
    broadcast = np.zeros(n_e, bool)
    broadcast[group[kind == -1]] = True
    record = np.zeros(n_e, bool)
    record[group[kind == -2]] = True
    period = np.floor(time * control_rate + TIME_TOLERANCE).astype(np.int64)
    step = np.append(np.diff(time), 0.0)
    at_jump = np.unique(group[kind == -3])
    at_jump = at_jump[at_jump > 0]
    step[at_jump - 1] = np.nextafter(time[at_jump], -np.inf) - time[at_jump - 1]
    return Events(time, step, control, broadcast, record, period, np.arange(n_e))


def run_event_table(loop: ClosedLoop, hw: Hardware, t_final: float, sample_rate: float,
                    settings: SampledSettings) -> Events:  # fmt: skip
    """The event table of a run (`integrate_sampled` and phalanx/env.py share it: the same
    instants give the same plant steps)."""
    return event_table(t_final, settings.control_rate, hw.offsets, sample_rate,
                       loop.discontinuities())  # fmt: skip


class Carry(NamedTuple):
    """What the scan carries from one event to the next."""

    y: FleetState  # plants, controller states (as of their last sample), motors
    tau: Array  # (F, 2) the held torque commands
    signals: ControllerSignals  # leaves (F, ...): of each follower's last sample
    received: Array  # (F, 3) what each controller used at its last sample
    angles: Array | None  # (F, 2) wheel angles (encoders)
    counts: Array | None  # (F, 2) the encoders' readings at each follower's last sample
    net: LinkState | None
    failed: Array  # bool: a guard was violated at some event
    failed_at: Array  # the event time of the first violation
    y_failed: FleetState  # the state there


class _Bodies(NamedTuple):
    """The state integrated between events."""

    leader_pose: Array
    plants: tuple
    motors: Array | None
    angles: Array | None


def _tree_where(cond: Array, new, old):
    return jax.tree.map(lambda a, b: jnp.where(cond, a, b), new, old)


def _rows_where(mask: Array, new, old):
    """Per follower row (leading axis F): `new` where mask, else `old`."""

    def pick(a, b):
        return jnp.where(mask.reshape(-1, *([1] * (a.ndim - 1))), a, b)

    return jax.tree.map(pick, new, old)


def _bodies_rates(t: Array, z: _Bodies, args) -> _Bodies:
    """The bodies under the held commands: eq. (2) for the leader, the plants' rates under the
    applied torques and tau_d(t), the motor lags, the wheel speeds."""
    loop, hw, ctrl, tau = args
    y = FleetState(z.leader_pose, z.plants, ctrl, z.motors)
    leader = unicycle_rates(z.leader_pose, loop.leader_motion(t))
    plants = loop._plant_rates(y, loop.applied_torque(tau, z.motors), loop.disturbances(t))
    angles = None
    if z.angles is not None:
        angles = hw.sensors.encoders.wheel_speeds(loop.follower_velocities(y))
    return _Bodies(leader, plants, loop.motor_rates(tau, z.motors), angles)


def _advance_bodies(loop, hw, ctrl, tau, z: _Bodies, t0, dt, stepping: Stepping, n: int):
    """`n` fixed steps of the plant solver over [t0, t0 + dt] (dt = 0: unchanged)."""
    solver = FIXED_SOLVERS[stepping.plant_solver]()
    term = diffrax.ODETerm(_bodies_rates)  # type: ignore[arg-type]
    args = (loop, hw, ctrl, tau)
    h = dt / n

    def one(k, z):
        t_a = t0 + k * h
        t_b = t_a + h
        state = solver.init(term, t_a, t_b, z, args)
        z_next, *_ = solver.step(term, t_a, t_b, z, args, state, made_jump=False)
        return z_next

    return jax.lax.fori_loop(0, n, one, z) if n > 1 else one(0, z)


def _controller_update(loop: ClosedLoop, hw: Hardware, ctrl: tuple, dots: tuple, mask,
                       stepping: Stepping) -> tuple:  # fmt: skip
    """Each group's states one period on where its followers sample, unchanged elsewhere."""
    out = []
    for g, state, dot in zip(loop.controllers, ctrl, dots, strict=True):
        update = jax.vmap(type(g.controller).sampled_update, in_axes=(0, 0, 0, None, None))
        new = update(g.controller, state, dot, hw.period, stepping.exact_filters)
        out.append(_rows_where(mask[np.array(g.slots)], new, state))
    return tuple(out)


class Sensed(NamedTuple):
    """What an event's instant gives the followers before they act (F rows each)."""

    measurement: Measurement  # as the sensors return it (noise, quantisation, encoders)
    received: Array  # (F, 3) what the network delivered
    true: tuple  # (poses, velocities, geometry, attack): the truth, for the record


def sense(loop, hw, guards, stepping: Stepping, carry: Carry, ev) -> tuple[Carry, Sensed]:
    """The first half of an event: the guards, the packets sent and delivered, the encoders
    read, the sensors' measurement. `ev` = (t, step, control, broadcast, period, number)."""
    t, _, control, broadcast, period, number = ev
    y = carry.y
    _, poses, velocities, geom, attack, received, m = loop._measure(t, y)
    rows = np.array(loop.followers)  # the guards from the measurement's own truth
    bad = violations_of(geom.l, poses[rows], velocities[rows], y, guards)
    violated = jnp.any(jnp.stack([jnp.any(v) for v in bad.values()]))
    first = violated & ~carry.failed
    key = jax.random.fold_in(hw.key, number)
    net = carry.net
    if hw.network is not None:
        due = broadcast & (period % hw.network.every == 0)
        net = hw.network.send(net, t, due, m.oracle.transmitted, attack, jax.random.fold_in(key, 1))
        net = hw.network.receive(net, t)
        received = net.held
    counts, encoder_velocity = carry.counts, None
    if carry.angles is not None:
        now = hw.sensors.encoders.count(carry.angles)
        encoder_velocity = hw.sensors.encoders.body_velocity(now, carry.counts, hw.period)
        counts = _rows_where(control, now, carry.counts)
    if hw.sensors is not None:
        m = hw.sensors.measure(m, jax.random.fold_in(key, 0), encoder_velocity)
    carry = carry._replace(
        counts=counts,
        net=net,
        failed=carry.failed | violated,
        failed_at=jnp.where(first, t, carry.failed_at),
        y_failed=_tree_where(first, y, carry.y_failed),
    )
    return carry, Sensed(m, received, (poses, velocities, geom, attack))


def act(loop, hw, stepping: Stepping, n_sub, carry: Carry, ev, sensed: Sensed, action=None):
    """The second half: the followers due compute and hold their torques and advance their
    states, the event is recorded, the bodies move to the next event. `action` = (mask (F,),
    torques (F, 2)) replaces the masked followers' controller torques (phalanx/env.py)."""
    t, dt, control, *_ = ev
    y = carry.y
    m, received = sensed.measurement, sensed.received
    tau_new, dots, sig_new = loop._control(y, m, received)
    if action is not None:
        tau_new = _rows_where(action[0], action[1], tau_new)
    ctrl = _controller_update(loop, hw, y.ctrl, dots, control, stepping)
    tau = _rows_where(control, tau_new, carry.tau)
    signals = _rows_where(control, sig_new, carry.signals)
    used = _rows_where(control, received, carry.received)
    poses, velocities, geom, attack = sensed.true
    record = _record(loop, t, poses, velocities, geom, m, signals, tau, attack, used)
    z = _Bodies(y.leader_pose, y.plants, y.motors, carry.angles)
    z = _advance_bodies(loop, hw, ctrl, tau, z, t, jnp.where(carry.failed, 0.0, dt), stepping,
                        n_sub)  # fmt: skip
    carry = carry._replace(
        y=FleetState(z.leader_pose, z.plants, ctrl, z.motors),
        tau=tau,
        signals=signals,
        received=used,
        angles=z.angles,
    )
    return carry, record


def _event(loop, hw, guards, stepping: Stepping, n_sub, carry: Carry, ev, action=None):
    """One event: `sense`, then `act`."""
    carry, sensed = sense(loop, hw, guards, stepping, carry, ev)
    return act(loop, hw, stepping, n_sub, carry, ev, sensed, action)


def _record(loop, t, poses, velocities, geom, m, signals, tau, attack, received) -> Record:
    """The output of an event (the continuous engine's Record; e1, e2 from the true geometry;
    tau the held command)."""
    tau_d = loop.disturbances(t)
    torque_input = loop.torque_input()
    if not torque_input.all():
        tau = jnp.where(torque_input[:, None], tau, jnp.nan)
        tau_d = jnp.where(torque_input[:, None], tau_d, jnp.nan)
    return Record(
        pose=poses,
        velocity=velocities,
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
        attack=attack,
        received=received,
    )


@eqx.filter_jit
def run_events(loop, hw, carry: Carry, events, guards, stepping: Stepping, n_sub: int,
               action=None):  # fmt: skip
    """A chunk of events in one compiled scan: (the carry after it, the record of every event)."""
    return jax.lax.scan(
        lambda c, ev: _event(loop, hw, guards, stepping, n_sub, c, ev, action), carry, events
    )


def initial_carry(loop: ClosedLoop, hw: Hardware, y0: FleetState, settings) -> Carry:
    """The carry at t = 0: the initial state, no torque yet, every receiver holding the
    leader's initial packet, the encoders read as if each wheel had turned at its initial speed
    for one period."""
    *_, received, m = loop._measure(jnp.asarray(0.0), y0)
    n_f = len(loop.followers)
    signals = jax.tree.map(
        lambda a: jnp.full((n_f, *a.shape), jnp.nan),
        ControllerSignals.of(jnp.zeros(()), jnp.zeros(())),
    )
    angles = counts = None
    if hw.sensors is not None and hw.sensors.encoders is not None:
        enc = hw.sensors.encoders
        angles = jnp.zeros((n_f, 2))
        counts = enc.count(-enc.wheel_speeds(m.velocity) * settings.period)
    net = None if hw.network is None else hw.network.initial_state(m.oracle.transmitted)
    return Carry(
        y=y0,
        tau=jnp.zeros((n_f, 2)),
        signals=signals,
        received=received,
        angles=angles,
        counts=counts,
        net=net,
        failed=jnp.asarray(False),
        failed_at=jnp.asarray(jnp.inf),
        y_failed=y0,
    )


def _chunks(events: Events, chunk_events: int) -> tuple[list[np.ndarray], int]:
    """(event indices per compiled call, the calls' common width): blocks of `chunk_events`
    events, or, for a shorter run, one block as wide as the next power of two (the width is
    what the compiled program depends on, so runs of other rates and lengths share it)."""
    n = len(events.time)
    width = min(chunk_events, 1 << max(0, int(np.ceil(np.log2(n)))))
    return [np.arange(i, min(i + width, n)) for i in range(0, n, width)], width


def _padded(events: Events, idx: np.ndarray, width: int) -> tuple:
    """Rows `idx` of the table as arrays, padded to `width` with no-op events (no step, no
    sample, no broadcast, no output)."""
    pad = width - len(idx)
    rows = np.concatenate([idx, np.full(pad, idx[-1])])
    live = np.arange(width) < len(idx)
    return (
        jnp.asarray(events.time[rows]),
        jnp.asarray(np.where(live, events.step[rows], 0.0)),
        jnp.asarray(events.control[rows] & live[:, None]),
        jnp.asarray(events.broadcast[rows] & live),
        jnp.asarray(events.period[rows]),
        jnp.asarray(events.number[rows]),
    )


LAG_STEPS = 2  # plant steps per motor time constant at least: the lag is a stiff mode


def substeps(events: Events, settings: SampledSettings, loop: ClosedLoop) -> int:
    """Plant steps per event interval: enough that none is longer than `plant_step`, nor than
    half the fastest motor lag (RK4 is stable to h/T = 2.785; a 2 ms lag in one 10 ms step
    diverges), rounded up to a power of two (the count is compiled in: runs at nearby rates
    share the program)."""
    longest = float(np.max(events.step, initial=0.0))
    step = settings.plant_step
    lags = None if loop.actuators is None else loop.actuators.lag
    if lags is not None and np.any(np.isfinite(np.asarray(lags))):
        step = min(step, float(np.nanmin(np.asarray(lags))) / LAG_STEPS)
    needed = max(1, int(np.ceil(longest / step - 1e-9)))
    return 1 << int(np.ceil(np.log2(needed)))


def integrate_sampled(
    loop: ClosedLoop,
    hw: Hardware,
    y0: FleetState,
    t_final: float,
    sample_rate: float,
    settings: SampledSettings,
    guards: Guards | None = None,
    on_progress: Callable[[float], None] | None = None,
) -> Trajectory:
    """Integrate the sampled-data loop over [0, t_final]; outputs at `sample_rate` Hz (the
    continuous engine's times). Failures, partial results and Ctrl-C as in `integrate`."""
    guards = Guards() if guards is None else guards
    at_start = failed_at_start(loop, y0, guards)
    if at_start is not None:
        return at_start
    events = run_event_table(loop, hw, t_final, sample_rate, settings)
    n_sub = substeps(events, settings, loop)
    chunks, width = _chunks(events, settings.chunk_events)
    carry = initial_carry(loop, hw, y0, settings)
    pieces: list[Record] = []
    times: list[np.ndarray] = []
    reached = 0.0
    failure: Failure | None = None
    with _interrupts_noted() as interrupted:
        try:
            for idx in chunks:
                carry, records = run_events(
                    loop, hw, carry, _padded(events, idx, width), guards, settings.stepping, n_sub
                )
                records = jax.device_get(records)
                keep = events.record[idx]
                failed = bool(carry.failed)
                if failed:
                    keep = keep & (events.time[idx] <= float(carry.failed_at))
                rows = np.nonzero(keep)[0]
                pieces.append(jax.tree.map(lambda a, r=rows: np.asarray(a)[r], records))
                times.append(events.time[idx][rows])
                if failed:
                    failure = _failure(loop, carry, guards)
                    break
                reached = float(events.time[idx[-1]])
                if on_progress is not None:
                    on_progress(min(1.0, reached / t_final))
                if interrupted():
                    raise KeyboardInterrupt
        except KeyboardInterrupt:
            partial = _trajectory(pieces, times, events, n_sub, reached, interrupted=True)
            raise RunInterrupted(reached, partial if pieces else None) from None
    return _trajectory(pieces, times, events, n_sub, failure=failure)


def _failure(loop: ClosedLoop, carry: Carry, guards: Guards) -> Failure:
    t = float(carry.failed_at)
    probe = ChunkOutput(None, carry.y_failed, np.asarray(t), np.asarray(False),
                        np.asarray(False), np.asarray(True), 0, 0)  # fmt: skip
    return _diagnose(loop, probe, t, guards)


def _trajectory(pieces, times, events, n_sub, reached=0.0, interrupted=False, failure=None):
    if interrupted:
        failure = Failure(reached, None, "run", "interrupted by the user")
    record = jax.tree.map(lambda *a: np.concatenate(a), *pieces)
    ts = np.concatenate(times)
    steps = int(np.sum(events.time <= (ts[-1] if len(ts) else 0.0))) * n_sub
    return Trajectory(ts=ts, record=record, failure=failure, num_steps=steps, num_rejected=0)
