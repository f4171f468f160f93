"""The host-loop driver of the step: bodies moved between compiled calls, on the host (a
network or a real robot later; a physics engine now, which the scan can also call back from
inside its compiled step, the faster way `simulate` takes).

Per event of the run's event table (sim/_sampled.event_table, the same table as the compiled
`lax.scan`), one compiled call runs the step of sim/_step.py: `sense`, `control`, and `advance`
of the bodies that JAX integrates (the leader, every plant with `rates` or a JAX `step`, the
motor lags, the wheel angles). It also returns what the host bodies need for the interval: the
torque that reaches their wheels and the wheel disturbance, both held. The host then steps each
host plant group (`Plant.host_world()`) and writes its state back into the carry, which lives on
the host as a few flat buffers (sim/_packing.py), so a call passes a handful of arrays, not
some two hundred. `HostStepper.sense` and `act` split an event where an agent or a remote
controller acts.

With JAX bodies only, a run through this driver is the scan's run (tests/sim/test_step.py:
every variable within 1e-12); with MuJoCo bodies it is the scan's run that calls MuJoCo back
(tests/plants/test_mujoco_env.py).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._closed_loop import ClosedLoop, FleetState
from ._driver import Piece, Trajectory, drive
from ._packing import Layout
from ._sampled import Events, chunk_rows, run_event_table, sampled_piece, substeps
from ._simulate import Guards, failed_at_start
from ._step import (
    Hardware,
    SampledSettings,
    Sensed,
    Stepping,
    StepState,
    advance,
    control,
    initial_state,
    sense,
)


class _HostGroup(NamedTuple):
    """A plant group stepped on the host: its index among the loop's plant groups, its
    follower slots, its world, and where its state's leaves sit in the packed carry."""

    position: int  # among the loop's plant groups
    slots: np.ndarray
    world: Any
    leaves: tuple[int, ...]  # leaf indices of the carry's flattened pytree (y.plants[index])


class _Static(NamedTuple):
    model: Any  # the non-array part of (loop, hw, guards)
    model_layout: Layout
    carry_layout: Layout
    record_layout: Layout
    sensed_layout: Layout
    stepping: Stepping
    n_sub: int


def _unpack(static: _Static, model_buffers, carry_buffers):
    loop, hw, guards = eqx.combine(static.model_layout.unpack(model_buffers), static.model)
    return loop, hw, guards, static.carry_layout.unpack(carry_buffers)


def _act(static: _Static, loop, hw, carry: StepState, ev, sensed: Sensed, action):
    """`control` (with `action` = (mask (F,), torques (F, 2)) in place of the masked
    followers' torques) and `advance` of the JAX bodies; for the host bodies, the applied
    torque and the wheel disturbance, both held over the interval (as `advance` holds them for
    a host body it steps itself)."""
    carry, record = control(loop, hw, static.stepping, carry, ev, sensed, action)
    applied = loop.applied_torque(carry.tau, carry.y.motors)  # the motors at the interval's start
    tau_d = loop.disturbances(ev[0])
    carry = advance(loop, hw, static.stepping, static.n_sub, carry, ev)
    packed = (static.carry_layout.pack(carry), static.record_layout.pack(record))
    return (*packed, applied, tau_d, carry.failed)


def _event_call(static: _Static, model_buffers, carry_buffers, ev, action):
    """One whole event in one compiled call."""
    loop, hw, guards, carry = _unpack(static, model_buffers, carry_buffers)
    carry, sensed = sense(loop, hw, guards, carry, ev)
    return _act(static, loop, hw, carry, ev, sensed, action)


def _sense_call(static: _Static, model_buffers, carry_buffers, ev):
    loop, hw, guards, carry = _unpack(static, model_buffers, carry_buffers)
    carry, sensed = sense(loop, hw, guards, carry, ev)
    return static.carry_layout.pack(carry), static.sensed_layout.pack(sensed)


def _act_call(static: _Static, model_buffers, carry_buffers, ev, sensed_buffers, action):
    loop, hw, _, carry = _unpack(static, model_buffers, carry_buffers)
    sensed = static.sensed_layout.unpack(sensed_buffers)
    return _act(static, loop, hw, carry, ev, sensed, action)


def _host_groups(loop: ClosedLoop, carry: StepState) -> list[_HostGroup]:
    """The plant groups stepped on the host, with the carry leaves of their states."""
    paths = jax.tree_util.tree_flatten_with_path(carry)[0]
    groups = []
    for i, g in enumerate(loop.plants):
        if type(g.plant).stepping != "host":
            continue
        prefix = jax.tree_util.tree_flatten_with_path(carry.y.plants[i])[0]
        want = len(prefix)
        leaves = tuple(k for k, (path, _) in enumerate(paths) if _under(path, ("y", "plants", i)))
        assert len(leaves) == want  # every leaf of the group's state, in order
        groups.append(_HostGroup(i, np.array(g.slots), g.plant.host_world(), leaves))
    return groups


def _under(path, prefix) -> bool:
    """The flattened path starts with attribute y, attribute plants, index i."""
    names = []
    for p in path[:3]:
        names.append(getattr(p, "name", getattr(p, "idx", getattr(p, "key", None))))
    return tuple(names) == prefix


def integrate_host(
    loop: ClosedLoop,
    hw: Hardware,
    y0: FleetState,
    t_final: float,
    sample_rate: float,
    settings: SampledSettings,
    guards: Guards | None = None,
    on_progress: Callable[[float], None] | None = None,
) -> Trajectory:
    """The sampled-data run with the host loop: the event table, chunks, guards, failures,
    Ctrl-C and progress of `integrate_sampled`, and bodies stepped on the host."""
    guards = Guards() if guards is None else guards
    events = run_event_table(loop, hw, t_final, sample_rate)
    n_sub = substeps(events, settings, loop)
    chunks, _ = chunk_rows(events, settings.chunk_events)
    stepper = HostStepper(loop, hw, guards, y0, events, settings, n_sub)

    def chunk(idx: np.ndarray) -> Piece:
        records = [stepper.event(int(k)) for k in idx]
        full = stepper.records(records, events.record[idx])
        return sampled_piece(loop, guards, events, idx, stepper.carry(), full, n_sub)

    return drive(
        (functools.partial(chunk, idx) for idx in chunks),
        t_final,
        at_start=lambda: failed_at_start(loop, y0, guards),
        on_progress=on_progress,
    )


class HostStepper:
    """The step driven from the host, one event of the table at a time: `event(k)` runs the
    whole event k, `sense(k)` and `act(k, sensed, action)` its two halves (phalanx.env puts an
    agent between them). Each is one compiled call with the carry packed in a few buffers,
    then the host bodies' own step over the interval. The programs are made at the first call
    (so that Ctrl-C while they compile interrupts a run before its first piece)."""

    def __init__(self, loop: ClosedLoop, hw: Hardware, guards: Guards, y0: FleetState,
                 events: Events, settings: SampledSettings, n_sub: int) -> None:  # fmt: skip
        self.loop, self.hw, self.y0, self.guards = loop, hw, y0, guards
        self.events, self.settings, self.n_sub = events, settings, n_sub
        self._programs: Any = None

    def _start(self) -> None:
        loop, hw, guards = self.loop, self.hw, self.guards
        carry = initial_state(loop, hw, self.y0)
        self.groups = _host_groups(loop, carry)
        dynamic, static_model = eqx.partition((loop, hw, guards), eqx.is_array)
        ev0 = self._row(0)
        sensed = eqx.filter_eval_shape(lambda c: sense(loop, hw, guards, c, ev0)[1], carry)
        sensed0 = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), sensed)
        shapes = eqx.filter_eval_shape(
            lambda c: control(loop, hw, self.settings.stepping, c, ev0, sensed0)[1], carry
        )
        self.record0 = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), shapes)
        stepping = dataclasses.replace(self.settings.stepping, host_bodies="driver")
        static = _Static(static_model, Layout(dynamic), Layout(carry), Layout(self.record0),
                         Layout(sensed0), stepping, self.n_sub)  # fmt: skip
        self.static = static
        self.model = static.model_layout.pack(dynamic)
        self._carry = tuple(np.asarray(b) for b in static.carry_layout.pack(carry))
        n_f = len(loop.followers)
        self.no_action = (np.zeros(n_f, bool), np.zeros((n_f, 2)))
        self._programs = tuple(
            jax.jit(functools.partial(f, static)) for f in (_event_call, _sense_call, _act_call)
        )

    def _row(self, k: int) -> tuple:
        e = self.events
        return (e.time[k], e.step[k], e.control[k], e.broadcast[k], e.period[k], e.number[k])

    def event(self, k: int, action=None) -> tuple | None:
        """Event k whole; its record's buffers if it is an output time (None otherwise)."""
        if self._programs is None:
            self._start()
        out = self._programs[0](self.model, self._carry, self._row(k), action or self.no_action)
        return self._finish(k, *out)

    def sense(self, k: int):
        """The first half of event k; the Sensed buffers that `act` takes (`sensed` unpacks
        them)."""
        if self._programs is None:
            self._start()
        carry, sensed = self._programs[1](self.model, self._carry, self._row(k))
        self._carry = tuple(np.asarray(b) for b in carry)
        return sensed

    def sensed(self, buffers) -> Sensed:
        return self.static.sensed_layout.unpack(buffers)

    def act(self, k: int, sensed, action=None) -> tuple | None:
        """The second half of event k, after `sense(k)` gave `sensed`; `action` = (mask (F,),
        torques (F, 2)) in place of the masked followers' controller torques."""
        action = action or self.no_action
        out = self._programs[2](self.model, self._carry, self._row(k), sensed, action)
        return self._finish(k, *out)

    def _finish(self, k, carry_b, record_b, applied, tau_d, failed) -> tuple | None:
        carry_np = [np.array(b) for b in carry_b]  # writable host copies
        dt = float(self.events.step[k])
        if self.groups and not bool(failed) and dt > 0.0:
            self._step_host(carry_np, np.asarray(applied), np.asarray(tau_d), dt)
        self._carry = tuple(carry_np)
        return tuple(np.asarray(b) for b in record_b) if self.events.record[k] else None

    def carry(self) -> StepState:
        """The carry now, as numpy."""
        if self._programs is None:
            self._start()
        return jax.tree.map(np.asarray, self.static.carry_layout.unpack(self._carry))

    def records(self, records: list, record_mask: np.ndarray):
        """The Record of a block of events (leaves with the block's event axis) from the
        buffers `event` returned; rows of non-output events are filler."""
        kept = [r for r in records if r is not None]
        if not kept:
            return jax.tree.map(lambda a: np.broadcast_to(a, (len(records), *a.shape)),
                                self.record0)  # fmt: skip
        stacked = tuple(np.stack(col) for col in zip(*kept, strict=True))
        return _expand(self.static.record_layout.unpack_rows(stacked), record_mask)

    def _step_host(self, carry_np: list[np.ndarray], applied: np.ndarray, tau_d: np.ndarray,
                   dt: float) -> None:  # fmt: skip
        """Each host group moved dt on the host; its new state written into the buffers."""
        layout = self.static.carry_layout
        for g in self.groups:
            spans = [layout.span(i) for i in g.leaves]
            leaves = [carry_np[b][s].reshape(shape) for b, s, shape in spans]
            state = jax.tree.unflatten(jax.tree.structure(self._group_state(g)), leaves)
            held = np.broadcast_to(tau_d[g.slots], (max(1, g.world.substeps(dt)), len(g.slots), 2))
            new = g.world.step(state, applied[g.slots], held, dt)
            for (b, s, _), leaf in zip(spans, jax.tree.leaves(new), strict=True):
                carry_np[b][s] = np.ravel(leaf)

    def _group_state(self, g: _HostGroup):
        return self.y0.plants[g.position]


def _expand(rec, record_mask: np.ndarray):
    """Records of the output events only, laid back on the block's event axis (rows of
    non-output events are copies: `sampled_piece` drops them)."""
    rows = np.clip(np.cumsum(record_mask) - 1, 0, None)
    return jax.tree.map(lambda a: a[rows], rec)
