"""The host-loop driver of the step: bodies that move outside JAX (a physics engine now; a
network or a real robot later).

Per event of the run's event table (sim/_sampled.event_table, the same table as the compiled
`lax.scan`), one compiled call runs the step of sim/_step.py: `sense`, `control`, and `advance`
of the bodies that JAX integrates (the leader, every plant with `rates` or a JAX `step`, the
motor lags, the wheel angles). It also returns what the host bodies need for the interval: the
torque that reaches their wheels and the wheel disturbance at each of their substeps. The host
then steps each host plant group (`Plant.host_world()`) and writes its state back into the
carry. The carry lives on the host as a few flat buffers (sim/_packing.py), so a call passes a
handful of arrays, not some two hundred.

With no host body, a run through this driver is the scan's run (tests/sim/test_host_loop.py:
every variable within 1e-12).
"""

from __future__ import annotations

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
    stepping: Stepping
    n_sub: int


def _host_call(static: _Static, model_buffers, carry_buffers, ev, sub_ts):
    """One event in one compiled call: the step with the JAX bodies advanced; the applied
    torque held over the interval and, for the host bodies, the disturbance at `sub_ts`
    (H, W): each host group's substep times (H, W, F, 2)."""
    loop, hw, guards = eqx.combine(static.model_layout.unpack(model_buffers), static.model)
    carry: StepState = static.carry_layout.unpack(carry_buffers)
    carry, sensed = sense(loop, hw, guards, carry, ev)
    carry, record = control(loop, hw, static.stepping, carry, ev, sensed)
    applied = loop.applied_torque(carry.tau, carry.y.motors)  # the motors at the interval's start
    tau_d = jax.vmap(jax.vmap(loop.disturbances))(sub_ts)
    carry = advance(loop, hw, static.stepping, static.n_sub, carry, ev)
    out = (static.carry_layout.pack(carry), static.record_layout.pack(record))
    return (*out, applied, tau_d, carry.failed)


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
    run = _HostRun(loop, hw, y0, guards, events, settings, n_sub)
    return drive(
        (functools.partial(run.chunk, idx) for idx in chunks),
        t_final,
        at_start=lambda: failed_at_start(loop, y0, guards),
        on_progress=on_progress,
    )


class _HostRun:
    """One run's compiled call, packed carry and host worlds (made at the first chunk, so that
    Ctrl-C while it compiles is a run interrupted before its first piece)."""

    def __init__(self, loop, hw, y0, guards, events: Events, settings: SampledSettings,
                 n_sub: int) -> None:  # fmt: skip
        self.loop, self.hw, self.y0, self.guards = loop, hw, y0, guards
        self.events, self.settings, self.n_sub = events, settings, n_sub
        self.program: Any = None

    def _start(self) -> None:
        loop, hw, guards = self.loop, self.hw, self.guards
        carry = initial_state(loop, hw, self.y0)
        self.groups = _host_groups(loop, carry)
        steps = [float(s) for s in self.events.step]
        self.width = max([1, *(g.world.substeps(dt) for g in self.groups for dt in steps)])
        dynamic, static_model = eqx.partition((loop, hw, guards), eqx.is_array)
        ev0 = self._row(0)
        shapes = eqx.filter_eval_shape(
            lambda c: control(loop, hw, self.settings.stepping, c, ev0,
                              sense(loop, hw, guards, c, ev0)[1])[1], carry)  # fmt: skip
        record0 = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), shapes)
        self.record0 = record0
        static = _Static(static_model, Layout(dynamic), Layout(carry), Layout(record0),
                         self.settings.stepping, self.n_sub)  # fmt: skip
        self.static = static
        self.model = static.model_layout.pack(dynamic)
        self.carry = tuple(np.asarray(b) for b in static.carry_layout.pack(carry))
        self.program = jax.jit(functools.partial(_host_call, static))

    def _row(self, k: int) -> tuple:
        e = self.events
        return (
            jnp.asarray(e.time[k]),
            jnp.asarray(e.step[k]),
            jnp.asarray(e.control[k]),
            jnp.asarray(e.broadcast[k]),
            jnp.asarray(e.period[k]),
            jnp.asarray(e.number[k]),
        )

    def chunk(self, idx: np.ndarray) -> Piece:
        if self.program is None:
            self._start()
        e = self.events
        records: list[tuple] = []
        failed = False
        for k in idx:
            dt = float(e.step[k])
            sub_ts = np.array([e.time[k] + np.arange(self.width) * (dt / max(1, n))
                               for n in (g.world.substeps(dt) for g in self.groups)] or
                              [np.full(self.width, e.time[k])])  # fmt: skip
            row = (e.time[k], e.step[k], e.control[k], e.broadcast[k], e.period[k], e.number[k])
            carry_b, record_b, applied, tau_d, failed_now = self.program(
                self.model, self.carry, row, sub_ts
            )
            carry_np = [np.array(b) for b in carry_b]  # writable host copies
            failed = bool(failed_now)
            if self.groups and not failed and dt > 0.0:
                self._step_host(carry_np, np.asarray(applied), np.asarray(tau_d), dt)
            self.carry = tuple(carry_np)
            if e.record[k]:
                records.append(tuple(np.asarray(b) for b in record_b))
            else:
                records.append(())
        carry = jax.tree.map(np.asarray, self.static.carry_layout.unpack(self.carry))
        kept = [r for r in records if r]
        if kept:
            stacked = tuple(np.stack(col) for col in zip(*kept, strict=True))
            full = _expand(self.static.record_layout.unpack_rows(stacked), e.record[idx])
        else:  # no output in this block: sampled_piece keeps none of these rows
            full = jax.tree.map(lambda a: np.broadcast_to(a, (len(idx), *a.shape)), self.record0)
        return sampled_piece(self.loop, self.guards, e, idx, carry, full, self.n_sub)

    def _step_host(self, carry_np: list[np.ndarray], applied: np.ndarray, tau_d: np.ndarray,
                   dt: float) -> None:  # fmt: skip
        """Each host group moved dt on the host; its new state written into the buffers."""
        layout = self.static.carry_layout
        for h, g in enumerate(self.groups):
            spans = [layout.span(i) for i in g.leaves]
            leaves = [carry_np[b][s].reshape(shape) for b, s, shape in spans]
            state = jax.tree.unflatten(jax.tree.structure(self._group_state(g)), leaves)
            n = g.world.substeps(dt)
            new = g.world.step(state, applied[g.slots], tau_d[h, :n][:, g.slots], dt)
            for (b, s, _), leaf in zip(spans, jax.tree.leaves(new), strict=True):
                carry_np[b][s] = np.ravel(leaf)

    def _group_state(self, g: _HostGroup):
        return self.y0.plants[g.position]


def _expand(rec, record_mask: np.ndarray):
    """Records of the output events only, laid back on the block's event axis (rows of
    non-output events are copies: `sampled_piece` drops them)."""
    rows = np.clip(np.cumsum(record_mask) - 1, 0, None)
    return jax.tree.map(lambda a: a[rows], rec)
