"""Simulate a batch of sampled-data runs that share one event table with `jax.vmap`.

The sampled engine (sim/_sampled.py) runs a fixed event table: the same instants, the same
plant steps, whatever the run's parameters. Runs whose tables are equal (control rate,
phases, t_final, output rate, discontinuity times) and whose loops, hardware and initial
states have one pytree layout (`sampled_structure_key`) step in lockstep, so their carries are
stacked (`jax.tree.map(jnp.stack)`) and the compiled scan of `run_events` is vmapped over the
batch axis, chunk by chunk: one dispatch, one program, `width` runs. Unlike the continuous
batch (sim/_batch.py) no lane waits for a slower one: every lane takes the same steps.

Fixed batch width, as in the continuous batch: a batch is padded to `width` lanes (copies of
the last run), so the compiled program depends only on the structure and on `width`. A lane's
bits depend only on its own inputs and the width, never on its neighbours or its position
(tests/sim/test_sampled_batch.py). Width 1 is the single-run engine itself
(`integrate_sampled`), bit for bit `phalanx.simulate`; a wider batch is a differently
vectorised XLA program whose results may differ from the single run in the last bits, so a
replay must use the same width (the sweep store records it).

Failures: each lane carries its own guard flag (`StepState.failed`); a lane that fails stops
moving (sim/_step.advance) and keeps its samples up to the failure and its `Failure`, exactly
as `integrate_sampled` gives them; its later records are ignored. Vmapped lanes share no
arithmetic, so a failed lane (NaN included) cannot change another's. The batch stops once
every run has failed or finished.

Bodies stepped on the host (`Plant.stepping == "host"`, MuJoCo) are not batched: their worlds
step one state at a time through a callback; the sweep runs them one by one
(`batchable_sampled`).
"""

from __future__ import annotations

import hashlib
import typing
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ._closed_loop import ClosedLoop, FleetState
from ._driver import RunLog, Trajectory
from ._sampled import (
    chunk_rows,
    integrate_sampled,
    padded_rows,
    run_event_table,
    sampled_piece,
    substeps,
)
from ._simulate import Guards, failed_at_start
from ._step import Hardware, SampledSettings, Stepping, StepState, event, initial_state


def batchable_sampled(loop: ClosedLoop) -> bool:
    """Whether a sampled run can be a vmapped lane: no body is stepped on the host."""
    return not any(type(g.plant).stepping == "host" for g in loop.plants)


def sampled_structure_key(
    loop: ClosedLoop,
    hw: Hardware,
    y0: FleetState,
    t_final: float,
    sample_rate: float,
    settings: SampledSettings,
    guards: Guards,
) -> str:
    """A hash that is equal for sampled runs that can share one batch: the same event table
    (every instant, step and flag), the same plant substeps, the same settings, and one
    pytree layout (static fields included) with equal leaf shapes and dtypes."""
    leaves, treedef = jax.tree.flatten((loop, hw, y0, guards))
    shapes = tuple(
        (tuple(np.shape(a)), str(np.asarray(a).dtype)) if eqx.is_array(a) else ("static", repr(a))
        for a in leaves
    )
    events = run_event_table(loop, hw, t_final, sample_rate)
    table = hashlib.sha256()
    for column in events:
        table.update(np.ascontiguousarray(column).tobytes())
    n_sub = substeps(events, settings, loop)
    text = repr((str(treedef), shapes, settings, n_sub, table.hexdigest()))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _stack(trees: Sequence):
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


def _lane(tree, k: int):
    return jax.tree.map(lambda a: a[k], tree)


@eqx.filter_jit
def run_events_batch(loops, hws, carries: StepState, events, guards, stepping: Stepping,
                     n_sub: int):  # fmt: skip
    """`run_events` vmapped over a leading batch axis of `loops`, `hws`, `carries` and
    `guards` (the events are shared): (the carries after the chunk, every event's record)."""

    def one(loop, hw, carry, guard):
        return jax.lax.scan(
            lambda c, ev: event(loop, hw, guard, stepping, n_sub, c, ev), carry, events
        )

    return jax.vmap(one)(loops, hws, carries, guards)


def simulate_sampled_batch(
    loops: Sequence[ClosedLoop],
    hws: Sequence[Hardware],
    y0s: Sequence[FleetState],
    t_final: float,
    sample_rate: float,
    settings: SampledSettings,
    guards: Sequence[Guards],
    width: int | None = None,
    on_chunk: Callable[[float], None] | None = None,
) -> list[Trajectory]:
    """Run every (loop, hw, y0, guards) over [0, t_final] in one vmapped scan of `width`
    lanes, chunk by chunk; one Trajectory per run, as `integrate_sampled` gives it (samples up
    to a failure, `failure`, plant steps). All runs must share their `sampled_structure_key`
    and none may have a host-stepped body. `width` defaults to len(loops); fewer runs are
    padded with copies of the last one. Width 1 runs each through `integrate_sampled`."""
    n = len(loops)
    if n == 0:
        return []
    width = n if width is None else width
    _check_batch(loops, hws, y0s, t_final, sample_rate, settings, guards, width)
    if width == 1:  # the single-run program: bit for bit `simulate`
        return [
            integrate_sampled(lp, hw, y, t_final, sample_rate, settings, g)
            for lp, hw, y, g in zip(loops, hws, y0s, guards, strict=True)
        ]
    events = run_event_table(loops[0], hws[0], t_final, sample_rate)
    n_sub = substeps(events, settings, loops[0])
    chunks, chunk_width = chunk_rows(events, settings.chunk_events)
    at_start = [failed_at_start(loops[k], y0s[k], guards[k]) for k in range(n)]
    lanes = list(range(n)) + [n - 1] * (width - n)  # padding: copies of the last run
    loops_b = _stack([loops[k] for k in lanes])
    hws_b = _stack([hws[k] for k in lanes])
    guards_b = _stack([guards[k] for k in lanes])
    carries = _stack([initial_state(loops[k], hws[k], y0s[k]) for k in lanes])
    logs = [RunLog() for _ in range(n)]
    active = np.array([a is None for a in at_start])
    for idx in chunks:
        if not active.any():
            break
        carries, records = run_events_batch(
            loops_b, hws_b, carries, padded_rows(events, idx, chunk_width), guards_b,
            settings.stepping, n_sub,
        )  # fmt: skip
        ends, records = jax.device_get((_ends(carries), records))
        for k in map(int, np.nonzero(active)[0]):
            piece = sampled_piece(loops[k], guards[k], events, idx, _lane(ends, k),
                                  _lane(records, k), n_sub)  # fmt: skip
            active[k] = logs[k].add(piece)
        if on_chunk is not None:
            on_chunk(min(1.0, float(events.time[idx[-1]]) / t_final))
    return [at_start[k] or logs[k].trajectory() for k in range(n)]


def _ends(carries: StepState) -> StepState:
    """What `sampled_piece` reads of a carry (the guard flag, its time, the state there),
    without copying the rest to the host: the other fields are left out (None)."""
    return typing.cast(StepState, _Ends(carries.failed, carries.failed_at, carries.y_failed))


class _Ends(typing.NamedTuple):
    failed: Array
    failed_at: Array
    y_failed: FleetState


def _check_batch(loops, hws, y0s, t_final, sample_rate, settings, guards, width: int) -> None:
    if len(loops) > width:
        raise ValueError(f"{len(loops)} runs do not fit a batch of width {width}")
    if not all(batchable_sampled(lp) for lp in loops):
        raise ValueError(
            "a run with a body stepped on the host (Plant.stepping 'host', e.g. MuJoCo) cannot "
            "be a vmapped lane: simulate it alone"
        )
    keys = {
        sampled_structure_key(lp, hw, y, t_final, sample_rate, settings, g)
        for lp, hw, y, g in zip(loops, hws, y0s, guards, strict=True)
    }
    if len(keys) != 1:
        raise ValueError("runs of one batch must share their structure (see sampled_structure_key)")
