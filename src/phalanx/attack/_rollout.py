"""One run as a differentiable function of the attack signals: the scenario's closed loop with
the reach's channels replaced, integrated chunk by chunk by `sim/_simulate.solve_chunk` and
cut into the objective's Trace. `jax.value_and_grad` of an objective of it is exact for the
steps taken (tests/attack/test_gradients.py).

Reverse mode keeps solver states: diffrax's checkpointed adjoint stores `checkpoints` of them per
chunk (each with the solver's dense-output stages and the chunk's output buffer, ~0.4 MB for
paper-sine), and with at least as many as the chunk's steps the backward sweep recomputes
nothing. Chunks are shortened to `segment` seconds so that few checkpoints suffice, and they are
differentiated one at a time (`Rollout.value_and_grad`), so the memory is one chunk's
(benchmarks/bench_attack.py).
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

from .._errors import AttackError
from .._signals import Signal
from ..network._attacks import FIELDS, LinkAttack, NetworkAttacks
from ..scenario._build import BuiltScenario
from ..sim._closed_loop import ClosedLoop, FleetState, restarted_controllers
from ..sim._simulate import padded_times, plan_chunks, sample_times, solve_body, solve_chunk_saving
from ._objective import Trace, least_clearance
from ._reach import Reach


@dataclasses.dataclass(frozen=True)
class GradientOptions:
    segment: float = 2.0  # [s] chunk length of the differentiated solve
    checkpoints: int = 256  # solver states kept per chunk
    max_steps: int = 8192  # per chunk (beyond `checkpoints` steps are recomputed, not lost)
    memory: float = 2e9  # [bytes] at most, the sampled loop's residuals (else recomputed)
    horizon: float | None = None  # [s] truncated backpropagation (None: the exact gradient)

    def __post_init__(self):
        if self.horizon is not None and not (
            isinstance(self.horizon, int | float) and 0.0 < self.horizon < math.inf
        ):
            raise AttackError(
                f"horizon = {self.horizon!r}: expected a positive time [s] (the span of "
                "truncated backpropagation)"
            )


def errors_only(loop: ClosedLoop, t: Array, y: FleetState):
    """What the built-in objectives need at each sample (a small checkpointed buffer)."""
    record = loop.record(t, y)
    return record.e1, record.e2


def errors_torques_attacks(loop: ClosedLoop, t: Array, y: FleetState):
    """What an objective of your own sees (Trace)."""
    record = loop.record(t, y)
    return record.e1, record.e2, record.tau, record.attack


def with_clearances(loop: ClosedLoop, t: Array, y: FleetState):
    """What `min_distance` needs: the errors and each follower's least clearance."""
    record = loop.record(t, y)
    rows = np.array(loop.followers)
    return record.e1, record.e2, least_clearance(record)[rows]


class RunStatus(NamedTuple):
    """How the rollout's chunks ended (arrays: the rollout is traced)."""

    successful: Array  # (chunks,) bool
    stopped_by_guard: Array
    t_end: Array
    steps: Array


def channel_entries(built: BuiltScenario, reach: Reach) -> list[int]:
    """For each attack entry of the built loop, the index of its channel. The scenario's
    attacks must be the reach's channels in order (attack/_synthesize.py builds it so), each
    expanded into its links in receiver order, as scenario/_build.py does."""
    parent = {e.follower: e.leader for e in built.scenario.formation.edges}
    owner = []
    for k, channel in enumerate(reach.channels):
        receivers = (
            [channel.receiver]
            if channel.receiver is not None
            else [f for f, lead in parent.items() if lead == channel.transmitter]
        )
        owner.extend([k] * len(receivers))
    entries = built.loop.attacks.entries
    if len(owner) != len(entries):
        raise AssertionError("the scenario's attacks are not the reach's channels")
    for k, entry in zip(owner, entries, strict=True):
        assert FIELDS[entry.field] == reach.channels[k].field
    return owner


class Rollout:
    """The differentiable run of a built scenario whose attacks are the reach's channels."""

    def __init__(
        self,
        built: BuiltScenario,
        reach: Reach,
        options: GradientOptions | None,
        full_trace: bool = False,
        clearance: bool = False,
    ):
        """`options` None: the scenario's own solver settings (a forward run, as `simulate`);
        `full_trace`: record torques and attacks too (an objective of your own); `clearance`:
        the followers' least clearances (min_distance)."""
        self.built, self.reach = built, reach
        self.save = errors_torques_attacks if full_trace else errors_only
        if clearance:
            self.save = with_clearances
        self.owner = channel_entries(built, reach)
        self.settings = built.settings
        self.horizon = None if options is None else options.horizon
        if options is not None:
            self.settings = dataclasses.replace(
                built.settings,
                segment=min(options.segment, built.settings.segment),
                checkpoints=options.checkpoints,
                max_steps=options.max_steps,
            )
        self.ts = sample_times(built.t_final, built.sample_rate)

    def loop_with(self, signals: tuple[Signal, ...]):
        return with_signals(self.built.loop, tuple(self.owner), signals)

    def _chunks(self, loop):
        chunks = plan_chunks(self.ts, loop.discontinuities(), self.settings.segment)
        return chunks, max(len(c.samples) for c in chunks)

    def _solve(self, loop, y, chunk, width):
        return solve_chunk_saving(
            loop, y, jnp.asarray(chunk.t0), jnp.asarray(chunk.t1),
            jnp.asarray(padded_times(self.ts, chunk, width)), self.settings, self.built.guards,
            self.save,
        )  # fmt: skip

    def _trace(self, pieces) -> Trace:
        fields = [jnp.concatenate(p) for p in zip(*pieces, strict=True)]
        if self.save is with_clearances:
            empty = jnp.zeros((len(self.ts), 0))
            return Trace(jnp.asarray(self.ts), fields[0], fields[1], empty, empty,
                         clearance=fields[2])  # fmt: skip
        if len(fields) == 2:  # errors_only: no torques or attacks recorded
            fields += [jnp.zeros((len(self.ts), 0)), jnp.zeros((len(self.ts), 0))]
        return Trace(jnp.asarray(self.ts), *fields)

    def _forward(self, loop):
        """Every chunk once: (the records' pieces, the state at each chunk's start, status)."""
        chunks, width = self._chunks(loop)
        y, starts, pieces, status = attacked_start(self.built, loop), [], [], []
        for c in chunks:
            starts.append(y)
            out = self._solve(loop, y, c, width)
            pieces.append(tuple(leaf[: len(c.samples)] for leaf in out.record))
            status.append((out.successful, out.stopped_by_guard, out.t_end, out.num_accepted))
            y = out.final
        ok, guard, t_end, steps = (jnp.stack(s) for s in zip(*status, strict=True))
        return pieces, starts, RunStatus(ok, guard, t_end, steps)

    def __call__(self, signals: tuple[Signal, ...]) -> tuple[Trace, RunStatus]:
        pieces, _, status = self._forward(self.loop_with(signals))
        return self._trace(pieces), status

    def value_and_grad(
        self,
        z: Array,
        make_signals: Callable[[Array], tuple[Signal, ...]],
        objective: Callable[[Trace], Array],
    ) -> tuple[Array, Array, RunStatus, Trace]:
        """objective(rollout(make_signals(z))) and its gradient in z, chunk by chunk: one
        forward sweep keeps each chunk's initial state, then the chunks are differentiated in
        reverse, each recomputed under jax.vjp and its residuals freed before the next. The
        memory is one chunk's (checkpoints x the solver state), not the run's; the cost is one
        forward sweep more than differentiating the whole chain at once. With
        `GradientOptions.horizon`, no cotangent crosses into an earlier span of `horizon`
        seconds (the spans' starts are the first chunk boundaries at or after each multiple)."""
        loop_of = lambda z: self.loop_with(make_signals(z))  # noqa: E731
        pieces, starts, status = self._forward(loop_of(z))
        value, pullback = jax.vjp(lambda p: objective(self._trace(p)), pieces)
        (d_pieces,) = pullback(jnp.ones_like(value))
        chunks, width = self._chunks(loop_of(z))
        dz = jnp.zeros_like(z)
        dy = jax.tree.map(jnp.zeros_like, starts[0])
        horizon = self.horizon
        for k in reversed(range(len(chunks))):
            c = chunks[k]
            if (
                horizon is not None
                and k + 1 < len(chunks)
                and (math.floor(chunks[k + 1].t0 / horizon) != math.floor(c.t0 / horizon))
            ):  # truncated backpropagation: no cotangent into an earlier span
                dy = jax.tree.map(jnp.zeros_like, dy)
            pad = width - len(c.samples)  # the padding samples get no cotangent
            d_record = tuple(jnp.pad(d, [(0, pad)] + [(0, 0)] * (d.ndim - 1)) for d in d_pieces[k])
            dz_k, dy = _chunk_pullback(
                self.built.loop, z, starts[k], jnp.asarray(c.t0), jnp.asarray(c.t1),
                jnp.asarray(padded_times(self.ts, c, width)), (d_record, dy), self.settings,
                self.built.guards, self.save, tuple(self.owner), make_signals,
            )  # fmt: skip
            dz = dz + dz_k
        if self.built.initial_velocities is not None:  # the initial state reads attack(0)
            dz = dz + _start_pullback(self.built.loop, z, self.built.y0,
                                      self.built.initial_velocities, dy, tuple(self.owner),
                                      make_signals)  # fmt: skip
        return value, dz, status, self._trace(pieces)


def attacked_start(built: BuiltScenario, loop: ClosedLoop) -> FleetState:
    """The initial state of a run of `loop` (the built loop with other attack signals): the
    controllers start from what they receive at t = 0, attack included, as `build` of that
    attack's scenario starts them."""
    if built.initial_velocities is None:
        return built.y0
    return restarted_controllers(loop, built.y0, built.initial_velocities)


@eqx.filter_jit
def _start_pullback(loop, z, y0, velocities, dy, owner, make_signals):
    """The cotangent of z from that of the initial state (through attack(0))."""

    def start(z):
        return restarted_controllers(with_signals(loop, owner, make_signals(z)), y0, velocities)

    _, vjp = jax.vjp(start, z)
    return vjp(dy)[0]


def with_signals(loop, owner: tuple[int, ...], signals: tuple[Signal, ...]):
    """`loop` whose attack entry i carries signals[owner[i]]."""
    entries = tuple(
        LinkAttack(e.receiver, e.field, signals[k])
        for k, e in zip(owner, loop.attacks.entries, strict=True)
    )
    attacks = NetworkAttacks(entries, loop.attacks.n_followers)
    return eqx.tree_at(lambda lp: lp.attacks, loop, attacks)


@eqx.filter_jit
def _chunk_pullback(loop, z, y, t0, t1, ts, cotangent, settings, guards, save, owner, make_signals):
    """The cotangents of (z, the chunk's initial state) from those of its record and final
    state: one compiled program for every chunk (times are arguments, not constants), so a
    run's 40 chunks are traced and compiled once, not once each."""

    def one_chunk(z, y):
        out = solve_body(with_signals(loop, owner, make_signals(z)), y, t0, t1, ts, settings,
                     guards, save)  # fmt: skip
        return tuple(out.record), out.final

    _, vjp = jax.vjp(one_chunk, z, y)
    return vjp(cotangent)


def first_failure(status: RunStatus, ts: np.ndarray) -> float | None:
    """The time at which a rollout stopped early (None if it ran through)."""
    ok = np.asarray(jax.device_get(status.successful)) & ~np.asarray(
        jax.device_get(status.stopped_by_guard)
    )
    if ok.all():
        return None
    return float(np.asarray(status.t_end)[np.argmin(ok)])
