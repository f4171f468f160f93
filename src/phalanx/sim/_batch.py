"""Simulate a batch of runs that share one program structure with `jax.vmap`.

Runs of a batch must share the structure of their ClosedLoop and initial state (pytree layout,
leaf shapes, static fields), the solver settings, the guards, the sample times and the chunk plan
(the same discontinuity times): `structure_key` says when two runs can be batched together.
Their ClosedLoop pytrees and initial states are stacked (`jax.tree.map(jnp.stack)`) and the
chunked integration of `sim/simulate.py` (`plan_chunks`, `solve_chunk`) is vmapped over the
batch axis.

Fixed batch width. A batch is always padded to `width` lanes (copies of the last run), so the
compiled program depends only on the structure and on `width`, never on how many runs happen to
be in a batch. A lane's result depends only on its own inputs (a vmapped while loop freezes the
lanes that have finished), so a run replayed alone in a batch of the same width is bit for bit
the run of the sweep, whatever its neighbours, the chunk size, the worker count or the order
(tests/sweep/test_batch.py checks this). Results of a width-W batch are NOT guaranteed to equal
the single-run `integrate` in the last bits (XLA vectorises the batched program differently), so a
replay must use the same width: the sweep store records it.

Cost on XLA CPU (benchmarks/bench_batch.py, docs/sweeps.md): a vmapped adaptive while loop runs
until the slowest lane finishes and each step costs about `width` single steps, so vmap mostly
saves Python/dispatch overhead per chunk; it pays when that overhead dominates.

Failures: a lane that fails (guard, non-finite state, solver failure) keeps its samples up to
the failure and its `Failure`, exactly like `simulate`; in later chunks its lane is filled with a
healthy lane's state (so it costs no extra steps and cannot hit max_steps again) and its outputs
are ignored. The batch stops once every lane has failed or finished.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._closed_loop import ClosedLoop, FleetState
from ._driver import RunLog, Trajectory
from ._simulate import (
    ChunkOutput,
    Guards,
    SolverSettings,
    continuous_piece,
    failed_at_start,
    padded_times,
    plan_chunks,
    sample_times,
    solve_chunk,
)


def structure_key(
    loop: ClosedLoop,
    y0: FleetState,
    t_final: float,
    sample_rate: float,
    settings: SolverSettings,
    guards: Guards,
) -> str:
    """A hash that is equal for runs that can share one batch (and one compiled program)."""
    leaves, treedef = jax.tree.flatten((loop, y0))
    shapes = tuple(
        (tuple(np.shape(a)), str(np.asarray(a).dtype)) if eqx.is_array(a) else ("static", repr(a))
        for a in leaves
    )
    jumps = tuple(float(x) for x in loop.discontinuities())
    text = repr((str(treedef), shapes, float(t_final), float(sample_rate), settings, guards, jumps))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _stack(trees: Sequence):
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


@eqx.filter_jit
def _solve_chunk_batch(loops, ys, t0, t1, ts, settings, guards) -> ChunkOutput:
    """`solve_chunk` vmapped over a leading batch axis of `loops` and `ys` (shared times).

    One lane is the single-run program with a unit axis added: vmap would turn its control flow
    into batched selects and make every step about 40 % dearer (benchmarks/bench_batch.py).
    """
    if jax.tree.leaves(ys)[0].shape[0] == 1:
        out = solve_chunk(_lane(loops, 0), _lane(ys, 0), t0, t1, ts, settings, guards)
        return jax.tree.map(lambda a: a[None], out)
    return jax.vmap(lambda loop, y: solve_chunk(loop, y, t0, t1, ts, settings, guards))(loops, ys)


def _lane(tree, k: int):
    return jax.tree.map(lambda a: a[k], tree)


def simulate_batch(
    loops: Sequence[ClosedLoop],
    y0s: Sequence[FleetState],
    t_final: float,
    sample_rate: float = 100.0,
    settings: SolverSettings | None = None,
    guards: Guards | None = None,
    width: int | None = None,
    on_chunk: Callable[[float], None] | None = None,
) -> list[Trajectory]:
    """Integrate every (loop, y0) over [0, t_final] in one vmapped program of `width` lanes.

    All runs must have the same `structure_key`. `width` defaults to len(loops); fewer runs are
    padded with copies of the last one. Returns one Trajectory per run, as `integrate` would
    (samples up to a failure, `failure`, step counts).
    """
    settings = SolverSettings() if settings is None else settings
    guards = Guards() if guards is None else guards
    n = len(loops)
    if n == 0:
        return []
    width = n if width is None else width
    _check_batch(loops, y0s, t_final, sample_rate, settings, guards, width)
    ts = sample_times(t_final, sample_rate)
    chunks = plan_chunks(ts, loops[0].discontinuities(), settings.segment)
    sample_width = max(len(c.samples) for c in chunks)
    lanes = list(range(n)) + [n - 1] * (width - n)  # padding: copies of the last run
    loops_b = _stack([loops[k] for k in lanes])
    ys = _stack([y0s[k] for k in lanes])
    at_start = [failed_at_start(loops[k], y0s[k], guards) for k in range(n)]
    logs = [RunLog() for _ in range(n)]
    active = np.array([a is None for a in at_start])
    for chunk in chunks:
        if not active.any():
            break
        if not active.all():
            ys = _refill(ys, active, lanes)
        out = _solve_chunk_batch(
            loops_b, ys, jnp.asarray(chunk.t0), jnp.asarray(chunk.t1),
            jnp.asarray(padded_times(ts, chunk, sample_width)), settings, guards,
        )  # fmt: skip
        out = jax.device_get(out)
        for k in map(int, np.nonzero(active)[0]):
            active[k] = logs[k].add(continuous_piece(loops[k], chunk, ts, _lane(out, k), guards))
        ys = out.final
        if on_chunk is not None:
            on_chunk(chunk.t1 / t_final)
    return [at_start[k] or logs[k].trajectory() for k in range(n)]


def _check_batch(loops, y0s, t_final, sample_rate, settings, guards, width: int) -> None:
    if len(loops) > width:
        raise ValueError(f"{len(loops)} runs do not fit a batch of width {width}")
    keys = {
        structure_key(lp, y, t_final, sample_rate, settings, guards)
        for lp, y in zip(loops, y0s, strict=True)
    }
    if len(keys) != 1:
        raise ValueError("runs of one batch must share their structure (see structure_key)")


def _refill(ys: FleetState, active: np.ndarray, lanes: list[int]) -> FleetState:
    """Replace the states of finished (failed) lanes, pads included, by a healthy lane's."""
    donor = int(np.nonzero(active)[0][0])
    src = np.array([j if active[run] else donor for j, run in enumerate(lanes)])
    return jax.tree.map(lambda a: jnp.asarray(np.asarray(a)[src]), ys)
