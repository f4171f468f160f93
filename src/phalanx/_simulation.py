"""One run: a scenario (or its built closed loop) in, the result Dataset out.

    scenario --build--> BuiltScenario --integrate (sim/)--> Trajectory --to_dataset--> Dataset

`simulate` raises SimulationError when the run stops early (a guard, the solver), carrying the
Dataset of every sample computed up to then; `phalanx run` writes it and exits with code 1.
Ctrl-C raises RunInterrupted (a KeyboardInterrupt) carrying the same.
"""

from __future__ import annotations

from typing import Any

import xarray as xr

from ._config import defer_dask_in_xarray, float64, require_float64
from ._errors import Problem, RunInterrupted, ScenarioError, SimulationError
from ._progress import Progress, run_bar
from ._shapes import TimeLike, Times
from .io._results import to_dataset
from .scenario._build import BuiltScenario
from .scenario._build import build as _build
from .scenario._schema import Scenario
from .sim import integrate_sampled
from .sim._simulate import integrate
from .sim._simulate import solve_chunk as _solve_chunk


@float64
def build(scenario: Scenario) -> BuiltScenario:
    """The engine objects of a scenario (resolved: random quantities drawn): the closed loop
    (`loop`), its initial state (`y0`), the solver settings and guards. `simulate` takes it as
    it takes a Scenario; its leaves are the differentiable inputs of `solve_chunk`."""
    try:
        return _build(scenario)
    except ValueError as exc:  # a value the schema admits but the engine cannot use
        raise ScenarioError(scenario._source, [Problem("", str(exc))]) from None


@float64
def simulate(model: Scenario | BuiltScenario, *, progress: Progress = False) -> xr.Dataset:
    """Simulate a scenario (or a built one) over [0, sim.t_final]; the result Dataset (the
    layout of result.nc, docs/results.md).

    `progress=True` shows a bar on stderr; a function is called with the fraction done after
    each integration chunk instead. A run that stops early (a guard: leader-follower distance,
    speed, position or a non-finite state; a solver failure) raises SimulationError with the
    partial Dataset, the robot, the quantity and the time; Ctrl-C raises RunInterrupted, a
    KeyboardInterrupt whose `dataset` holds the chunks completed before it (None if none was:
    the program was still being compiled)."""
    defer_dask_in_xarray()  # a run needs no dask: xarray need not import it (nor scipy with it)
    built = model if isinstance(model, BuiltScenario) else build(model)
    name = built.scenario.name
    try:
        with run_bar(name, built.t_final, progress) as on_progress:
            traj = run_trajectory(built, on_progress)
    except RunInterrupted as exc:
        if exc.trajectory is not None:
            exc.dataset = to_dataset(built, exc.trajectory)
        raise
    ds = to_dataset(built, traj)
    failure = traj.failure
    if failure is not None:
        robot = built.robot_ids[failure.robot] if failure.robot is not None else None
        raise SimulationError(
            f"{name}: run stopped — {failure.message(built.robot_ids)}",
            dataset=ds,
            robot=robot,
            quantity=failure.quantity,
            time=failure.time,
            reason=failure.reason,
        )
    return ds


def run_trajectory(built: BuiltScenario, on_progress=None):
    """The built run's samples: the continuous engine, or the sampled-data one when the
    scenario has a control rate (a body stepped outside JAX, such as MuJoCo's, is called back
    from inside its compiled scan)."""
    if built.hardware is not None and built.sampled is not None:
        return integrate_sampled(
            built.loop, built.hardware, built.y0, built.t_final, built.sample_rate,
            built.sampled, built.guards, on_progress=on_progress,
        )  # fmt: skip
    return integrate(
        built.loop, built.y0, built.t_final, built.sample_rate, built.settings, built.guards,
        on_progress=on_progress,
    )  # fmt: skip


def solve_chunk(loop, y0, t0: TimeLike, t1: TimeLike, ts: Times, settings, guards) -> Any:
    """Integrate a built closed loop over [t0, t1] (no discontinuity inside) and record it at
    the times `ts`: the pure, jit-compiled core of `simulate`, differentiable in reverse mode
    with respect to any leaf of `loop` (gains, robot parameters, attack amplitudes) or `y0`
    (tests/sim/test_gradients.py). Returns (record, final state, end time, solver result,
    stopped by a guard, accepted and rejected steps). Needs JAX in float64 (phalanx's
    functions scope it themselves; here it is the caller's: `with jax.enable_x64(True):`)."""
    require_float64("phalanx.solve_chunk")
    return _solve_chunk(loop, y0, t0, t1, ts, settings, guards)
