"""The differentiable run on the sampled-data engine: the scenario's own digital loop (the
event table and the step of sim/_sampled.py, `sim.control_rate`, sensors, motors, network),
with the reach's channels carrying the attack signals, as one function of the parameters z.

- Forward (`SampledRollout.__call__`): `integrate_sampled`, the program `simulate` runs, so a
  baseline's value is the value `phalanx run` gives its scenario.
- Gradient (`value_and_grad`): one compiled program, `jax.value_and_grad` of the objective
  through a `lax.scan` over every event. A sampled loop reads the attack only at its events
  (what a leader transmits at an instant, eq. 5), so the signals are evaluated at every event
  time before the scan and each event receives its values as an input: the reverse sweep then
  carries no cotangent of the basis' control points from event to event.
- Memory: reverse mode keeps each event's residuals. When all of them would exceed
  `GradientOptions.memory`, the events are cut into spans that fit it, each recomputed in the
  backward sweep (`jax.checkpoint`): memory bounded by one span's residuals, at the price of
  one more forward sweep.
- `GradientOptions.horizon`: truncated backpropagation, for loops whose sensitivity grows
  without bound (a chaotic closed loop: paper-sine at 100 Hz, docs/attacks.md). The events are
  cut into spans of `horizon` seconds and no cotangent crosses a span's start, so the
  gradient counts each attack's effect on the errors of its own span only.
- Noise, packet loss and jitter are drawn from the run's seed by event number, as in
  `simulate`: a fixed draw per run, so the objective is a deterministic function of z.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .._signals import Constant, Signal
from ..network._attacks import LinkAttack, NetworkAttacks
from ..scenario._build import BuiltScenario
from ..sim import Events, Record, integrate_sampled, run_event_table, substeps
from ..sim import event as step_event
from ..sim import initial_state as step_initial_state
from ..sim._closed_loop import restarted_controllers
from ._objective import Trace, least_clearance
from ._reach import Reach
from ._rollout import GradientOptions, RunStatus, attacked_start, channel_entries, with_signals


@dataclasses.dataclass(frozen=True, eq=False)
class _Times:
    """The output times as a static argument of a compiled program (hashed by value): the
    objectives select their window with numpy."""

    ts: np.ndarray

    def __hash__(self) -> int:
        return hash(self.ts.tobytes())

    def __eq__(self, other) -> bool:
        return isinstance(other, _Times) and np.array_equal(self.ts, other.ts)


class _Plan(NamedTuple):
    """A run's events laid out for the scan: (spans, events per span, ...) arrays."""

    rows: tuple  # the event rows (t, dt, due, broadcast, period, number), each (S, L, ...)
    outputs: np.ndarray  # (T,) flat indices of the output events
    n_sub: int
    checkpointed: bool
    truncated: bool  # no cotangent crosses a span's start (`GradientOptions.horizon`)
    n_events: int


def held_attack(entries_signals: tuple[Signal, ...], times: Array) -> Array:
    """(..., entries): each attack entry's signal at every event time."""
    flat = jnp.ravel(times)
    return jnp.stack([jax.vmap(s)(flat).reshape(times.shape) for s in entries_signals], axis=-1)


def with_held(loop, values: Array):
    """`loop` whose attack entry i is the constant values[i]: the attack of one event."""
    entries = tuple(
        LinkAttack(e.receiver, e.field, Constant(values[i]))
        for i, e in enumerate(loop.attacks.entries)
    )
    return eqx.tree_at(lambda lp: lp.attacks, loop,
                       NetworkAttacks(entries, loop.attacks.n_followers))  # fmt: skip


def _saved(full: bool, detected: bool = False, clearance: bool = False,
           rows: tuple[int, ...] = ()) -> Callable[[Record], tuple]:  # fmt: skip
    """What a run keeps of each output: the errors, the torques and attacks too (`full`), the
    detector's statistic when one runs (a stealthy attack's constraint), and last the
    followers' least clearances (`clearance`, of the robots `rows`: min_distance)."""

    def save(r: Record) -> tuple:
        kept: tuple[Array, ...] = (r.e1, r.e2, r.tau, r.attack) if full else (r.e1, r.e2)
        if detected:
            assert r.detection is not None  # the scenario's hardware has a detector
            kept += (r.detection.statistic,)
        if clearance:
            kept += (least_clearance(r)[np.array(rows)],)
        return kept

    return save


def trace_of(ts: np.ndarray, saved: tuple, detected: bool = False,
             clearance: bool = False) -> Trace:  # fmt: skip
    """The objective's Trace; its times a numpy array (the objectives select their window with
    numpy, also inside the compiled gradient)."""
    gap = saved[-1] if clearance else None
    saved = saved[:-1] if clearance else saved
    fields = list(saved[:-1] if detected else saved)
    if len(fields) == 2:  # errors only: no torques or attacks recorded
        fields += [jnp.zeros((len(ts), 0)), jnp.zeros((len(ts), 0))]
    e1, e2, tau, attack = fields
    return Trace(ts, e1, e2, tau, attack, saved[-1] if detected else None, gap)  # type: ignore[arg-type]


class SampledRollout:
    """The differentiable run of a built sampled-data scenario whose attacks are the reach's
    channels (the interface of attack/_rollout.Rollout)."""

    def __init__(
        self,
        built: BuiltScenario,
        reach: Reach,
        options: GradientOptions | None,
        full_trace: bool = False,
        clearance: bool = False,
    ):
        assert built.hardware is not None and built.sampled is not None
        self.built, self.reach, self.full_trace = built, reach, full_trace
        self.clearance = clearance
        self.rows = tuple(built.loop.followers)
        self.detected = built.hardware.detection is not None
        self.owner = channel_entries(built, reach)
        self.options = GradientOptions() if options is None else options
        self.horizon = self.options.horizon
        events = run_event_table(built.loop, built.hardware, built.t_final, built.sample_rate)
        self.ts = events.time[events.record]  # the output times (as `sample_times`)
        self._plans: dict[tuple, _Plan] = {}

    def loop_with(self, signals: tuple[Signal, ...]):
        return with_signals(self.built.loop, tuple(self.owner), signals)

    def __call__(self, signals: tuple[Signal, ...]) -> tuple[Trace, RunStatus]:
        """The run `simulate` makes of these signals: its Trace (up to a failure) and status."""
        b = self.built
        assert b.hardware is not None and b.sampled is not None
        loop = self.loop_with(signals)
        run = integrate_sampled(loop, b.hardware, attacked_start(b, loop), b.t_final,
                                b.sample_rate, b.sampled, b.guards)  # fmt: skip
        saved = _saved(self.full_trace, self.detected, self.clearance, self.rows)(run.record)
        trace = trace_of(np.asarray(run.ts), tuple(jnp.asarray(a) for a in saved), self.detected,
                         self.clearance)  # fmt: skip
        broke = run.failure is not None
        t_end = run.failure.time if run.failure is not None else b.t_final
        status = RunStatus(
            jnp.asarray([True]), jnp.asarray([broke]), jnp.asarray([t_end]),
            jnp.asarray([run.num_steps]),
        )  # fmt: skip
        return trace, status

    def plan(self, loop) -> _Plan:
        """The event layout of a run of `loop` (cached by its discontinuities, which set the
        event table): spans of events that fit `options.memory`, padded with no-op events."""
        key = tuple(float(x) for x in loop.discontinuities())
        if key not in self._plans:
            b = self.built
            assert b.hardware is not None and b.sampled is not None
            events = run_event_table(loop, b.hardware, b.t_final, b.sample_rate)
            n_sub = substeps(events, b.sampled, loop)
            n = len(events.time)
            per_event = max(residual_bytes(self, loop, events, n_sub), 1)
            checkpointed = n * per_event > self.options.memory
            horizon = self.horizon
            if horizon is not None:  # spans of the horizon (memory: one span's if checkpointed)
                span = max(1, math.ceil(n * horizon / b.t_final))
            else:
                span = max(1, int(self.options.memory // per_event))
            span = min(span, n)
            rows = _span_rows(events, math.ceil(n / span), span)
            outputs = np.nonzero(events.record)[0]
            self._plans[key] = _Plan(rows, outputs, n_sub, checkpointed, horizon is not None, n)
        return self._plans[key]

    def value_and_grad(
        self,
        z: Array,
        make_signals: Callable[[Array], tuple[Signal, ...]],
        objective: Callable[[Trace], Array],
    ) -> tuple[Array, Array, RunStatus, Trace]:
        """objective(rollout(make_signals(z))) and its gradient in z in one compiled program
        (`objective` and `make_signals` are static: hashable by value, so problems that share
        them share the program)."""
        b = self.built
        assert b.hardware is not None and b.sampled is not None
        plan = self.plan(self.loop_with(make_signals(z)))
        value, grad, saved, failed, failed_at = _value_and_grad(
            b.loop, b.hardware, b.y0, b.initial_velocities, jnp.asarray(z), plan.rows,
            jnp.asarray(plan.outputs), tuple(self.owner), make_signals, objective,
            _Times(self.ts), b.guards, b.sampled.stepping, plan.n_sub, plan.checkpointed,
            plan.truncated, self.full_trace, self.detected, self.clearance, self.rows,
        )  # fmt: skip
        t_end = jnp.where(failed, failed_at, b.t_final)
        status = RunStatus(jnp.asarray([True]), failed[None], t_end[None],
                           jnp.asarray([plan.n_events * plan.n_sub]))  # fmt: skip
        return value, grad, status, trace_of(self.ts, saved, self.detected, self.clearance)


def _span_rows(events: Events, n_spans: int, span: int) -> tuple:
    """The event rows padded to n_spans x span with no-op events (no step, no sample, no
    broadcast) at the last event's time, shaped (n_spans, span, ...)."""
    n = len(events.time)
    pad = n_spans * span - n
    idx = np.concatenate([np.arange(n), np.full(pad, n - 1)])
    live = np.arange(n_spans * span) < n
    cols = (
        events.time[idx],
        np.where(live, events.step[idx], 0.0),
        events.control[idx] & live[:, None],
        events.broadcast[idx] & live,
        events.period[idx],
        events.number[idx],
    )
    return tuple(jnp.asarray(c.reshape(n_spans, span, *c.shape[1:])) for c in cols)


def _event_fn(loop, hw, guards, stepping, n_sub, save):
    def one(carry, x):
        ev, held = x
        carry, record = step_event(with_held(loop, held), hw, guards, stepping, n_sub, carry, ev)
        return carry, save(record)

    return one


def residual_bytes(rollout: SampledRollout, loop, events: Events, n_sub: int) -> int:
    """What reverse mode keeps of one event (the shapes of its pullback's residuals)."""
    b = rollout.built
    hw, sampled = b.hardware, b.sampled
    assert hw is not None and sampled is not None
    save = _saved(rollout.full_trace, rollout.detected, rollout.clearance, rollout.rows)
    one = _event_fn(loop, hw, b.guards, sampled.stepping, n_sub, save)
    carry = jax.eval_shape(lambda: step_initial_state(loop, hw, b.y0))
    ev = tuple(jax.ShapeDtypeStruct(np.shape(c[0]), jnp.asarray(c[0]).dtype)
               for c in (events.time, events.step, events.control, events.broadcast,
                         events.period, events.number))  # fmt: skip
    held = jax.ShapeDtypeStruct((len(loop.attacks.entries),), jnp.float64)

    def pullback(c, e, h):
        return jax.vjp(lambda c: one(c, (e, h)), c)[1]

    leaves = jax.tree.leaves(jax.eval_shape(pullback, carry, ev, held))
    return int(sum(math.prod(x.shape) * x.dtype.itemsize for x in leaves))


@eqx.filter_jit
def _value_and_grad(loop, hw, y0, velocities, z, rows, outputs, owner, make_signals, objective,
                    times, guards, stepping, n_sub, checkpointed, truncated, full,
                    detected, clearance, robots):  # fmt: skip
    save = _saved(full, detected, clearance, robots)

    def run(z):
        signals = make_signals(z)
        attacked = with_signals(loop, owner, signals)
        held = held_attack(tuple(signals[k] for k in owner), rows[0])
        one = _event_fn(attacked, hw, guards, stepping, n_sub, save)

        def span(carry, xs):
            rows_k, held_k, later = xs
            if truncated:  # no cotangent into an earlier span (the first keeps its start's)
                stopped = jax.lax.stop_gradient(carry)
                carry = jax.tree.map(lambda a, b: jnp.where(later, a, b), stopped, carry)
            return jax.lax.scan(one, carry, (rows_k, held_k))

        if checkpointed:
            span = jax.checkpoint(span)
        start = y0 if velocities is None else restarted_controllers(attacked, y0, velocities)
        carry0 = step_initial_state(attacked, hw, start)
        later = jnp.arange(rows[0].shape[0]) > 0
        carry, saved = jax.lax.scan(span, carry0, (rows, held, later))
        saved = tuple(a.reshape(-1, *a.shape[2:])[outputs] for a in saved)
        trace = trace_of(times.ts, saved, detected)
        return objective(trace), (saved, carry.failed, carry.failed_at)

    (value, (saved, failed, failed_at)), grad = jax.value_and_grad(run, has_aux=True)(z)
    return value, grad, saved, failed, failed_at
