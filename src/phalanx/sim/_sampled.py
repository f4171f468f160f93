"""Sampled-data control: each follower's controller runs on a computer at a fixed rate.

At a follower's sample instants t_k (k / control_rate plus its phase offset) the controller
reads its sensors (hardware/_sensors.py) and what the network delivered (network/_channel.py),
computes a torque that is held (zero-order hold) until its next sample, and advances its own
states (DSC filter, a_hat, RBF weights, theta_r) by one period: forward Euler, the linear
filters exactly under the held input (FollowerController.sampled_update). Between the
instants only the bodies move: the leader's pose, the followers' plants, the motor lags and
the wheel angles, 25 numbers for the paper's five robots instead of 5,875, integrated by a
fixed-step diffrax solver (`plant_substeps` steps per interval; no step crosses an instant).
One event is the step of sim/_step.py: sense, control, advance.

The whole run is one event table (host side, `event_table`): every sample instant of every
follower, every output time and every packet broadcast, in time order. One compiled
`lax.scan` runs a chunk of events; the chunk driver of sim/_driver.py chains chunks (progress,
Ctrl-C, the samples computed so far) as it does for the continuous engine. Guards are checked
at every event; a run that fails keeps its samples up to the failure, and
`Trajectory.failure` says who, what and when.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._closed_loop import ClosedLoop, FleetState
from ._driver import Piece, Trajectory, drive
from ._simulate import Guards, failed_at_start, sample_times
from ._step import Hardware, SampledSettings, Stepping, StepState, event, failure_of, initial_state

TIME_TOLERANCE = 1e-9  # [s] instants closer than this are one event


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


def run_event_table(loop: ClosedLoop, hw: Hardware, t_final: float, sample_rate: float) -> Events:
    """The event table of a run (every driver of the step shares it: the same instants give
    the same plant steps)."""
    return event_table(t_final, float(hw.control_rate), hw.offsets, sample_rate,
                       loop.discontinuities())  # fmt: skip


@eqx.filter_jit
def run_events(loop, hw, carry: StepState, events, guards, stepping: Stepping, n_sub: int):
    """A chunk of events in one compiled scan: (the carry after it, the record of every event)."""
    return jax.lax.scan(
        lambda c, ev: event(loop, hw, guards, stepping, n_sub, c, ev), carry, events
    )


def chunk_rows(events: Events, chunk_events: int) -> tuple[list[np.ndarray], int]:
    """(event indices per compiled call, the calls' common width): blocks of `chunk_events`
    events, or, for a shorter run, one block as wide as the next power of two (the width is
    what the compiled program depends on, so runs of other rates and lengths share it)."""
    n = len(events.time)
    width = min(chunk_events, 1 << max(0, int(np.ceil(np.log2(n)))))
    return [np.arange(i, min(i + width, n)) for i in range(0, n, width)], width


def padded_rows(events: Events, idx: np.ndarray, width: int) -> tuple:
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
    on_progress=None,
) -> Trajectory:
    """Integrate the sampled-data loop over [0, t_final]; outputs at `sample_rate` Hz (the
    continuous engine's times). Failures, partial results and Ctrl-C as in `integrate` (the
    same chunk driver)."""
    guards = Guards() if guards is None else guards
    events = run_event_table(loop, hw, t_final, sample_rate)
    n_sub = substeps(events, settings, loop)
    chunks, width = chunk_rows(events, settings.chunk_events)
    held: list[StepState] = []  # the carry between chunks (made in the first: Ctrl-C while it
    # compiles is a run interrupted before its first piece)

    def run(idx: np.ndarray) -> Piece:
        if not held:
            held.append(initial_state(loop, hw, y0))
        carry, records = run_events(
            loop, hw, held[0], padded_rows(events, idx, width), guards, settings.stepping, n_sub
        )
        held[0] = carry
        return sampled_piece(loop, guards, events, idx, carry, jax.device_get(records), n_sub)

    return drive(
        (functools.partial(run, idx) for idx in chunks),
        t_final,
        at_start=lambda: failed_at_start(loop, y0, guards),
        on_progress=on_progress,
    )


def sampled_piece(loop: ClosedLoop, guards: Guards, events: Events, idx: np.ndarray,
                  carry: StepState, records, n_sub: int) -> Piece:  # fmt: skip
    """A block of events `idx` as the driver's Piece: the records of its output events (up to
    a failure), its plant steps, and the failure if a guard was violated in it."""
    keep = events.record[idx]
    failed = bool(carry.failed)
    if failed:
        keep = keep & (events.time[idx] <= float(carry.failed_at))
    rows = np.nonzero(keep)[0]
    last = float(carry.failed_at) if failed else float(events.time[idx[-1]])
    return Piece(
        record=jax.tree.map(lambda a: np.asarray(a)[rows], records),
        ts=events.time[idx][rows],
        steps=int(np.sum(events.time[idx] <= last)) * n_sub,
        rejected=0,
        reached=float(events.time[idx[-1]]),
        failure=failure_of(loop, carry, guards) if failed else None,
    )
