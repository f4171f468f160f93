"""Integrate a ClosedLoop with diffrax: adaptive (told every discontinuity) or fixed step.

Failures are never carried on silently: a guard event stops the solve when a leader-follower
distance gets too small, a speed or position diverges, or the state is not finite; solver
failures (step-size collapse, too many steps) are returned, not raised.
Discontinuities (piecewise leader commands, pulse edges) are chunk boundaries: no step crosses
one, for the adaptive and the fixed-step methods alike. Either way the samples
computed up to then are kept and `Trajectory.failure` says which robot, quantity and time.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.flatten_util import ravel_pytree

from ..formation._geometry import pair_geometry
from ._closed_loop import ClosedLoop, ControllerGroup, FleetState, PlantGroup, Record
from ._driver import Failure, Piece, Trajectory, drive
from ._program_cache import call_cached, call_stored
from ._solvers import ADAPTIVE_SOLVERS, FIXED_SOLVERS


@dataclasses.dataclass(frozen=True)
class SolverSettings:
    """How to step (static: a change recompiles)."""

    method: str = "tsit5"  # one of ADAPTIVE_SOLVERS or FIXED_SOLVERS
    rtol: float = 1e-6
    atol: float = 1e-8
    dt: float = 1e-3  # the step of fixed-step methods; the first trial step of adaptive ones
    max_steps: int = 2_000_000  # per chunk
    segment: float = 4.0  # [s] chunk length for progress and partial results (plus a chunk
    # boundary at every discontinuity); fixed in simulated time, so a run's first T seconds do
    # not depend on t_final
    checkpoints: int | None = None  # reverse mode: solver states kept per chunk (diffrax's
    # RecursiveCheckpointAdjoint; None: log(max_steps), recomputing O(n log n) steps). Enough
    # for every step of a chunk makes a gradient one forward and one backward sweep (attack/)


def _f64(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


class Guards(eqx.Module):
    """Limits beyond which a run is declared failed. Arrays, not compile-time constants: runs
    that differ only in their limits share one compiled program."""

    # [m] leader-follower distance l (the controller divides by l)
    min_distance: np.ndarray | float = eqx.field(default=0.05, converter=_f64)
    max_speed: np.ndarray | float = eqx.field(default=50.0, converter=_f64)  # [m/s], [rad/s]
    max_position: np.ndarray | float = eqx.field(default=1.0e5, converter=_f64)  # [m]


def _guard_violations(loop: ClosedLoop, y: FleetState, guards: Guards):
    """Boolean arrays per guard (True = violated)."""
    pose, velocity = loop.follower_poses(y), loop.follower_velocities(y)
    lead_poses = jnp.concatenate([y.leader_pose[None], pose])[loop.leader_rows()]
    geom = pair_geometry(lead_poses, pose, loop.sensor_offset)
    return violations_of(geom.l, pose, velocity, y, guards)


def violations_of(l: Array, pose: Array, velocity: Array, y: FleetState, guards: Guards):
    """The guards on the followers' distances l (F,), poses (F, 3) and velocities (F, 2), and
    on every leaf of the state being finite (for a caller that has them already)."""
    finite = jnp.stack([jnp.all(jnp.isfinite(leaf)) for leaf in jax.tree.leaves(y)])
    return {
        "distance": l < guards.min_distance,
        "speed": jnp.any(jnp.abs(velocity) > guards.max_speed, axis=-1),
        "position": jnp.any(jnp.abs(pose[:, :2]) > guards.max_position, axis=-1),
        "finite": ~finite,
    }


# The same check on the host (the state at t = 0, a diagnosis): one compiled program instead of
# a few dozen single operations, each compiled (or loaded from the persistent cache) on first use,
# and a stored one (sim/_program_cache.py): tracing it was 0.15 s of a warm run's start.
_guard_violations_jit = eqx.filter_jit(_guard_violations)


def _guard_violations_now(loop: ClosedLoop, y: FleetState, guards: Guards) -> dict:
    """The guards' verdicts as numpy arrays (reducing a JAX array compiles a program)."""
    out = call_stored("guard_violations", _guard_violations, _guard_violations_jit, loop, y,
                      guards)  # fmt: skip
    return {k: np.asarray(v) for k, v in jax.device_get(out).items()}


def _event_fn(guards: Guards):
    def cond_fn(t, y, args, **kwargs):
        loop = args
        v = _guard_violations(loop, y, guards)
        return (
            jnp.any(v["distance"])
            | jnp.any(v["speed"])
            | jnp.any(v["position"])
            | jnp.any(v["finite"])
        )

    return cond_fn


class ChunkOutput(NamedTuple):
    """One chunk's solve: the samples, the last state, and how the solve ended."""

    record: Any  # a Record, leaves (samples, ...) (solve_chunk_saving: what `save` returns)
    final: FleetState  # the state at t_end
    # arrays of a solve (numpy after jax.device_get); numpy arrays and ints in the probe of
    # `failed_at_start`
    t_end: Array | np.ndarray  # where the solve stopped (t1, unless it stopped early)
    successful: Array | np.ndarray  # bool: diffrax.RESULTS.successful (a guard stop is too)
    max_steps_reached: Array | np.ndarray  # bool: diffrax.RESULTS.max_steps_reached
    stopped_by_guard: Array | np.ndarray  # bool: a guard event ended the solve
    num_accepted: Array | int
    num_rejected: Array | int


def _rms_norm(x: Array) -> Array:
    """The RMS norm of the (flat) error estimate, as one fused reduction.

    diffrax's default norm is one dot product per leaf, each a library call on the CPU backend.
    Gradients are stopped: the norm only chooses step sizes and accepts steps, so a derivative
    of a solution is the derivative along the steps that were taken (and sqrt has none at 0).
    """
    x = jax.lax.stop_gradient(x)
    return jnp.sqrt(jnp.mean(x * x))


def _full_record(loop: ClosedLoop, t: Array, y: FleetState) -> Record:
    return loop.record(t, y)


@eqx.filter_jit
def solve_chunk(loop, y0, t0, t1, ts, settings, guards) -> ChunkOutput:
    """Integrate over one chunk [t0, t1] that contains no discontinuity of the vector field.

    A pure, jit-compiled function of its array inputs and differentiable in reverse mode (diffrax's
    checkpointed adjoint): `jax.grad` of a cost of `record` with respect to any leaf of `loop`
    (gains, robot parameters, attack amplitudes) or of `y0` is exact for the steps taken
    (tests/sim/test_gradients.py). `integrate` chains chunks on the host and is not traceable.

    The solver sees the state as one flat vector: on a pytree, every stage of a Runge-Kutta step
    would update each leaf separately, and on XLA's CPU backend each update is a kernel of its own.
    """
    return solve_body(loop, y0, t0, t1, ts, settings, guards, _full_record)


@eqx.filter_jit
def solve_chunk_saving(loop, y0, t0, t1, ts, settings, guards, save) -> ChunkOutput:
    """`solve_chunk` recording `save(loop, t, y)` (a module-level function: it is static) at
    `ts` instead of the whole Record. In reverse mode the output buffer is part of every
    checkpointed solver state, so a gradient that needs only the errors should save only them
    (attack/_rollout.py)."""
    return solve_body(loop, y0, t0, t1, ts, settings, guards, save)


def solve_body(loop, y0, t0, t1, ts, settings, guards, save) -> ChunkOutput:
    """The traceable body of the two (for a caller that compiles a larger program around it)."""
    flat0, unflatten = ravel_pytree(y0)
    term = diffrax.ODETerm(lambda t, y, args: ravel_pytree(args.vector_field(t, unflatten(y)))[0])
    controller: diffrax.AbstractStepSizeController
    if settings.method in ADAPTIVE_SOLVERS:
        solver = ADAPTIVE_SOLVERS[settings.method]()
        controller = diffrax.PIDController(rtol=settings.rtol, atol=settings.atol, norm=_rms_norm)
    else:
        solver = FIXED_SOLVERS[settings.method]()
        controller = diffrax.ConstantStepSize()
    guard = _event_fn(guards)
    save_fn = lambda t, y, args: save(args, t, unflatten(y))  # noqa: E731
    sol = diffrax.diffeqsolve(
        term,
        solver,
        t0=t0,
        t1=t1,
        dt0=jnp.minimum(settings.dt, t1 - t0),
        y0=flat0,
        args=loop,
        saveat=diffrax.SaveAt(
            subs=[diffrax.SubSaveAt(ts=ts, fn=save_fn), diffrax.SubSaveAt(t1=True)]
        ),
        stepsize_controller=controller,
        event=diffrax.Event(lambda t, y, args, **kw: guard(t, unflatten(y), args)),
        max_steps=settings.max_steps,
        adjoint=diffrax.RecursiveCheckpointAdjoint(checkpoints=settings.checkpoints),
        throw=False,
    )
    record, final = sol.ys
    return ChunkOutput(
        record=record,
        final=unflatten(final[-1]),
        t_end=sol.ts[1][-1],
        successful=sol.result == diffrax.RESULTS.successful,
        max_steps_reached=sol.result == diffrax.RESULTS.max_steps_reached,
        stopped_by_guard=jnp.any(jnp.asarray(sol.event_mask)),
        num_accepted=sol.stats["num_accepted_steps"],
        num_rejected=sol.stats["num_rejected_steps"],
    )


class Chunk(NamedTuple):
    t0: float
    t1: float
    samples: np.ndarray  # indices into the sample times


def plan_chunks(ts: np.ndarray, jumps: np.ndarray, segment: float) -> list[Chunk]:
    """Split [0, t_final] at every discontinuity and at every multiple of `segment` seconds (for
    progress and for keeping partial results). A chunk that ends at a discontinuity ends one float
    before it, so no step ever evaluates the vector field on both sides of a jump (the same
    convention as diffrax's jump_ts); a sample belongs to the chunk whose [t0, next t0) holds it.
    """
    t_final = float(ts[-1])
    jumps = np.unique(jumps[(jumps > 0.0) & (jumps < t_final)])
    splits = segment_splits(t_final, segment)
    starts = np.unique(np.concatenate([[0.0], jumps, splits]))
    chunks = []
    for k, t0 in enumerate(starts):
        if k + 1 < len(starts):
            nxt = starts[k + 1]
            t1 = float(np.nextafter(nxt, -np.inf)) if nxt in jumps else float(nxt)
            idx = np.nonzero((ts >= t0) & (ts < nxt))[0]
        else:
            t1 = t_final
            idx = np.nonzero(ts >= t0)[0]
        chunks.append(Chunk(float(t0), t1, idx))
    return chunks


def segment_splits(t_final: float, segment: float) -> np.ndarray:
    """The multiples of `segment` strictly inside (0, t_final)."""
    splits = np.arange(1, int(np.ceil(t_final / segment)) + 1) * segment
    return splits[splits < t_final]


def sample_times(t_final: float, rate: float) -> np.ndarray:
    n = int(np.floor(t_final * rate + 1e-9))
    ts = np.arange(n + 1) / rate
    return ts if ts[-1] >= t_final - 1e-12 else np.append(ts, t_final)


def padded_times(ts: np.ndarray, chunk: Chunk, width: int) -> np.ndarray:
    """A chunk's sample times padded to `width` with t1 (one compiled program for every
    chunk: the padding samples are dropped)."""
    t_pad = np.full(width, chunk.t1)
    t_pad[: len(chunk.samples)] = ts[chunk.samples]
    return t_pad


def failed_at_start(loop: ClosedLoop, y0: FleetState, guards: Guards) -> Trajectory | None:
    """A run whose initial state already violates a guard: its t = 0 sample and why (None if
    the initial state is fine)."""
    if not any(np.any(v) for v in _guard_violations_now(loop, y0, guards).values()):
        return None
    record0 = jax.tree.map(lambda a: np.asarray(a)[None], loop.record(jnp.asarray(0.0), y0))
    probe = ChunkOutput(
        record0, y0, np.asarray(0.0), np.asarray(True), np.asarray(False), np.asarray(True), 0, 0
    )
    return Trajectory(np.zeros(1), record0, diagnose(loop, probe, 0.0, guards), 0, 0)


def continuous_piece(loop, chunk: Chunk, ts: np.ndarray, out: ChunkOutput, guards: Guards) -> Piece:
    """A solved chunk as the driver's Piece: its samples up to where it ended, its step
    counts, and the failure if the solve stopped early (`integrate` and sim/_batch.py)."""
    t_end = float(out.t_end)
    ok = bool(out.successful) and not bool(out.stopped_by_guard)
    n_ok = len(chunk.samples) if ok else int(np.sum(ts[chunk.samples] <= t_end))
    return Piece(
        record=jax.tree.map(lambda a: np.asarray(a)[:n_ok], out.record),
        ts=ts[chunk.samples[:n_ok]],
        steps=int(out.num_accepted),
        rejected=int(out.num_rejected),
        reached=chunk.t1,
        failure=None if ok else diagnose(loop, out, t_end, guards),
    )


def integrate(
    loop: ClosedLoop,
    y0: FleetState,
    t_final: float,
    sample_rate: float = 100.0,
    settings: SolverSettings = SolverSettings(),
    guards: Guards | None = None,
    on_progress: Callable[[float], None] | None = None,
) -> Trajectory:
    """Integrate `loop` from `y0` over [0, t_final]; outputs sampled at `sample_rate` Hz.

    The integration is split into chunks (see `plan_chunks`), each one call of the same compiled
    program (`solve_chunk`, through the program cache of sim/_program_cache.py where it is on:
    a later process then does not trace it again), driven by the chunk driver of
    sim/_driver.py: `on_progress(fraction)` after each, a guard violation or a solver failure
    ends the run early with the samples computed so far, and Ctrl-C raises RunInterrupted
    (a KeyboardInterrupt) with them, whenever it comes (while the program is traced or
    compiled too).
    """
    guards = Guards() if guards is None else guards
    ts = sample_times(t_final, sample_rate)
    chunks = plan_chunks(ts, loop.discontinuities(), settings.segment)
    width = max(len(c.samples) for c in chunks)
    state = {"y": y0}

    def solve(chunk: Chunk) -> Piece:
        out = call_cached(
            "solve_chunk", solve_chunk, loop, state["y"], jnp.asarray(chunk.t0),
            jnp.asarray(chunk.t1), jnp.asarray(padded_times(ts, chunk, width)), settings, guards,
        )  # fmt: skip
        out = jax.device_get(out)
        state["y"] = out.final
        return continuous_piece(loop, chunk, ts, out, guards)

    return drive(
        (functools.partial(solve, c) for c in chunks),
        t_final,
        at_start=lambda: failed_at_start(loop, y0, guards),
        on_progress=on_progress,
    )


GUARD_TEXT = {
    "distance": ("leader-follower distance l", "fell below the minimum distance"),
    "speed": ("velocity (v, omega)", "exceeded the maximum speed (divergence)"),
    "position": ("position", "exceeded the maximum position (divergence)"),
    "finite": ("state", "is not finite (NaN or inf)"),
}


def diagnose(loop: ClosedLoop, out: ChunkOutput, t_end: float, guards: Guards) -> Failure:
    """Turn a chunk that ended early into a Failure naming robot, quantity and time."""
    y_last = out.final
    violations = _guard_violations_now(loop, y_last, guards)
    violations = {k: np.asarray(v) for k, v in violations.items()}
    if violations["finite"].any():
        return Failure(t_end, _first_nonfinite_robot(loop, y_last), *GUARD_TEXT["finite"])
    for key in ("distance", "speed", "position"):
        bad = np.atleast_1d(violations[key])
        if bad.any():
            robot: int | None = int(np.array(loop.followers)[np.argmax(bad)])
            return Failure(t_end, robot, *GUARD_TEXT[key])
    # A solver failure: the last accepted state is finite; say whose derivative is not.
    deriv = loop.vector_field(jnp.asarray(t_end), y_last)
    robot = _first_nonfinite_robot(loop, deriv)
    quantity = "state derivative" if robot is not None else "solver"
    if bool(out.max_steps_reached):
        reason = "the solver reached max_steps (increase sim.max_steps, or the run is too stiff)"
    else:
        reason = (
            "the solver failed (step size collapsed: the vector field is not finite or too stiff)"
        )
    return Failure(t_end, robot, quantity, reason)


def _first_nonfinite_robot(loop: ClosedLoop, y: FleetState) -> int | None:
    n_f = len(loop.followers)
    bad = np.zeros(n_f, bool)
    groups: list[tuple[PlantGroup | ControllerGroup, Any]] = [
        *zip(loop.plants, y.plants, strict=True),
        *zip(loop.controllers, y.ctrl, strict=True),
    ]
    for group, state in groups:
        for leaf in jax.tree.leaves(state):
            rows = np.asarray(~jnp.isfinite(leaf)).reshape(len(group.slots), -1).any(axis=1)
            bad[np.array(group.slots)] |= rows
    if bad.any():
        return int(np.array(loop.followers)[np.argmax(bad)])
    if not np.all(np.isfinite(np.asarray(y.leader_pose))):
        return loop.root
    return None
