"""The optimiser loop: Adam (optax) on the basis parameters z from seeded restarts, ascending
the objective through the differentiable rollout, with a checkpoint after every iteration
(`resume`), and the best attack replayed as `phalanx run` replays attack.toml.

A rollout that a guard stops (the formation broke: a follower came within sim.min_distance
of its leader, a speed diverged) is the attacker's strongest result: the restart stops there
and that attack is kept as its best; the replay then fails the same way.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import xarray as xr

from .._config import float64
from .._errors import AttackError
from ..analysis._metrics import window_in_span
from ..scenario._build import BuiltScenario
from ..scenario._schema import Scenario
from ._basis import Basis, FourierBasis, SplineBasis
from ._budget import Budget, parse_budget
from ._objective import Objective, Trace, make_objective
from ._problem import AttackProblem, with_controller
from ._reach import Link, make_reach
from ._rollout import GradientOptions, first_failure
from ._stealth import StealthCheck, stealthy_scenario, undetected

DEFAULT_GRADIENT = GradientOptions()


@dataclasses.dataclass(frozen=True)
class Iteration:
    """What the progress callback receives after each gradient evaluation."""

    restart: int
    iteration: int
    value: float  # the objective at this iterate (nan if the run broke)
    best: float  # the best value so far over all restarts
    broke_at: float | None


@dataclasses.dataclass(frozen=True, eq=False)
class AttackSynthesis:
    """The result of `synthesize_attack`."""

    problem: AttackProblem
    scenario: Scenario  # the found attack, a complete scenario (attack.toml)
    z: np.ndarray  # its parameters (channel, parameter)
    value: float | None  # its objective, replayed as `phalanx run` does (None: the run broke)
    optimiser_value: float  # the same attack's objective in the differentiated solve
    failure: str | None  # why the replay stopped early, if it did
    dataset: xr.Dataset  # the replay
    history: xr.Dataset  # per restart and iteration: objective, gradient norm, broke
    best_restart: int
    evaluations: int  # objective + gradient evaluations done (this call and resumed ones)
    seconds: float  # wall time of this call
    stealth: StealthCheck | None = None  # a stealthy attack's replay: its alarms, its scale

    @property
    def objective(self) -> Objective:
        return self.problem.objective

    def to_toml(self) -> str:
        return self.scenario.to_toml()


def _basis(name: str, knot_spacing: float, budget: Budget, f_max: float | None) -> Basis:
    if name == "spline":
        return SplineBasis(knot_spacing)
    if name == "fourier":
        band = f_max if f_max is not None else budget.band
        if band is None:
            raise AttackError("the Fourier basis needs a band limit (--band, or f_max=)")
        return FourierBasis(band)
    raise AttackError(f"basis: unknown {name!r}; one of spline, fourier")


def _follower_slot(built: BuiltScenario, follower: int | None) -> int | None:
    if follower is None:
        return None
    ids = [built.robot_ids[i] for i in built.loop.followers]
    if follower not in ids:
        raise AttackError(
            f"follower {follower} is not a follower of {built.scenario.name} "
            f"(followers: {', '.join(map(str, ids))})"
        )
    return ids.index(follower)


def _check_finite_positive(**values) -> None:
    for key, value in values.items():
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise AttackError(f"{key} = {value!r} must be a positive number")


@float64
def setup_problem(
    scenario: Scenario | str | os.PathLike,
    *,
    objective: str | Callable[[Trace], Any] = "rms_e1",
    budget: str | dict | Budget = "v=1.0,omega=1.0",
    energy: float | None = None,
    band: float | None = None,
    links: str | tuple[Link, ...] | None = None,
    window: tuple[float, float] | None = None,
    objective_window: str | tuple[float, float] | None = None,
    follower: int | None = None,
    controller: str | None = None,
    basis: str = "spline",
    knot_spacing: float = 0.05,
    f_max: float | None = None,
    objective_options: dict | None = None,
    gradient: GradientOptions = DEFAULT_GRADIENT,
    horizon: float | None = None,
    stealthy: str | dict | None = None,
) -> AttackProblem:
    """The problem of `synthesize_attack` (its arguments are documented there)."""
    if horizon is not None:
        gradient = dataclasses.replace(gradient, horizon=horizon)
    from ..scenario._load import load_scenario

    scn = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if stealthy is not None:
        scn = stealthy_scenario(scn, stealthy)
    if controller is not None:
        scn = with_controller(scn, controller)
    budget_ = parse_budget(budget, energy, band)
    basis_ = _basis(basis, knot_spacing, budget_, f_max)
    reach = make_reach(scn, budget_.fields, links, window)
    t_final = scn.sim.t_final
    if isinstance(objective_window, tuple):
        objective_window = f"{objective_window[0]}:{objective_window[1]}"
    try:
        win = window_in_span(0.0, t_final, objective_window)
    except ValueError as exc:
        raise AttackError(f"objective window: {exc}") from None

    def make(built: BuiltScenario) -> Objective:
        slot = _follower_slot(built, follower)
        return make_objective(
            objective, win.t_start, win.t_end, slot, follower, **(objective_options or {})
        )

    return AttackProblem.create(scn, reach, budget_, basis_, make, gradient,
                                stealthy=stealthy is not None)  # fmt: skip


@dataclasses.dataclass(frozen=True)
class OptimiserOptions:
    iterations: int = 30
    restarts: int = 3
    learning_rate: float = 0.15  # Adam's step in z (z = 1: the bound a_max before tanh)
    init_scale: float = 0.5  # the restarts' initial z ~ N(0, init_scale^2)
    seed: int = 0

    def __post_init__(self):
        for key in ("iterations", "restarts"):
            value = getattr(self, key)
            if not (isinstance(value, int) and 1 <= value <= 100_000):
                raise AttackError(f"{key} = {value!r}: expected a whole number, 1 to 100000")
        _check_finite_positive(learning_rate=self.learning_rate, init_scale=self.init_scale)


class _State:
    """The optimiser's state over all restarts: what the checkpoint file holds."""

    def __init__(self, shape: tuple[int, ...], options: OptimiserOptions, initial):
        """`initial(rng)`: a restart's starting point (rng seeded by (seed, restart))."""
        n_r, n_i = options.restarts, options.iterations
        self.value = np.full((n_r, n_i), np.nan)
        self.grad_norm = np.full((n_r, n_i), np.nan)
        self.broke_at = np.full((n_r, n_i), np.nan)
        self.done = np.zeros(n_r, int)  # iterations done per restart
        self.finished = np.zeros(n_r, bool)  # stopped early (the formation broke)
        self.z = np.zeros((n_r, *shape))
        self.mu = np.zeros((n_r, *shape))
        self.nu = np.zeros((n_r, *shape))
        self.best_z = np.zeros((n_r, *shape))
        self.best_value = np.full(n_r, -np.inf)  # sense x objective; inf: the run broke
        for r in range(n_r):
            self.z[r] = initial(np.random.default_rng([options.seed, r]))

    def to_dataset(self, problem: AttackProblem, fingerprint: str) -> xr.Dataset:
        labels = [c.label for c in problem.reach.channels]
        dims_z = ("restart", "channel", "parameter")
        return xr.Dataset(
            {
                "objective": (("restart", "iteration"), self.value),
                "gradient_norm": (("restart", "iteration"), self.grad_norm),
                "broke_at": (("restart", "iteration"), self.broke_at),
                "iterations_done": ("restart", self.done),
                "finished": ("restart", self.finished),
                "z": (dims_z, self.z),
                "adam_mu": (dims_z, self.mu),
                "adam_nu": (dims_z, self.nu),
                "best_z": (dims_z, self.best_z),
                "best_score": ("restart", self.best_value),
            },
            coords={"channel": labels},
            attrs={
                "fingerprint": fingerprint,
                "objective": problem.objective.describe(),
                "objective_unit": problem.objective.unit,
                "budget": problem.budget.describe(),
                "basis": problem.basis.name,
            },
        )

    @classmethod
    def from_dataset(cls, ds: xr.Dataset, options: OptimiserOptions) -> _State:
        state = cls.__new__(cls)
        expected = (options.restarts, options.iterations)
        if tuple(ds.objective.shape) != expected:
            raise AttackError(
                f"resume: the checkpoint has {ds.objective.shape} (restarts, iterations), "
                f"the options ask for {expected}"
            )
        state.value = ds.objective.values.copy()
        state.grad_norm = ds.gradient_norm.values.copy()
        state.broke_at = ds.broke_at.values.copy()
        state.done = ds.iterations_done.values.astype(int).copy()
        state.finished = ds.finished.values.astype(bool).copy()
        for name, var in (
            ("z", "z"),
            ("mu", "adam_mu"),
            ("nu", "adam_nu"),
            ("best_z", "best_z"),
            ("best_value", "best_score"),
        ):
            setattr(state, name, ds[var].values.copy())
        return state


Step = Callable[[jax.Array], tuple[float, float, jax.Array, float | None]]
"""z -> (score = sense x objective (inf: the run broke), objective, gradient of the score,
the time the run broke or None)."""


def ascend(
    step: Step,
    state: _State,
    options: OptimiserOptions,
    *,
    sense: float = 1.0,
    on_iteration: Callable[[Iteration], None] | None = None,
    after_iteration: Callable[[_State], None] | None = None,
) -> int:
    """Adam ascent of the score from each restart's state (continuing where `state` stopped);
    the number of evaluations made."""
    import optax

    adam = optax.adam(options.learning_rate)
    shape = state.z.shape[1:]
    treedef = jax.tree.structure(adam.init(jnp.zeros(shape)))
    best_all = float(np.max(state.best_value)) if state.done.any() else -math.inf
    made = 0
    for r in range(options.restarts):
        if state.finished[r] or state.done[r] >= options.iterations:
            continue
        z = jnp.asarray(state.z[r])
        count = jnp.asarray(state.done[r], dtype=jnp.int32)
        opt_state = jax.tree.unflatten(
            treedef, [count, jnp.asarray(state.mu[r]), jnp.asarray(state.nu[r])]
        )
        for it in range(int(state.done[r]), options.iterations):
            score, value, grad, broke = step(z)
            made += 1
            state.value[r, it] = np.nan if broke is not None else value
            state.broke_at[r, it] = np.nan if broke is None else broke
            state.grad_norm[r, it] = float(jnp.linalg.norm(grad))
            if score > state.best_value[r]:
                state.best_value[r], state.best_z[r] = score, np.asarray(z)
            best_all = max(best_all, score)
            state.done[r] = it + 1
            if broke is not None or not np.all(np.isfinite(np.asarray(grad))):
                state.finished[r] = True
            else:  # optax minimises: the negated score
                updates, opt_state = adam.update(-grad, opt_state, z)
                z = optax.apply_updates(z, updates)
            _, mu, nu = jax.tree.leaves(opt_state)
            state.z[r], state.mu[r], state.nu[r] = np.asarray(z), np.asarray(mu), np.asarray(nu)
            if after_iteration is not None:
                after_iteration(state)
            if on_iteration is not None:
                shown = best_all * sense if math.isfinite(best_all) else math.nan
                on_iteration(
                    Iteration(r, it, math.nan if broke is not None else value, shown, broke)
                )
            if state.finished[r]:
                break
    return made


def _write_checkpoint(path: Path, ds: xr.Dataset) -> None:
    from ..io._atomic import atomic_path

    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine="h5netcdf")


def _read_checkpoint(path: Path, fingerprint: str) -> xr.Dataset:
    try:
        with xr.open_dataset(path, engine="h5netcdf") as ds:
            ds = ds.load()
    except (OSError, ValueError) as exc:
        raise AttackError(f"resume: cannot read {path}: {exc}") from None
    if ds.attrs.get("fingerprint") != fingerprint:
        raise AttackError(
            f"resume: {path} is the checkpoint of another problem (scenario, reach, budget, "
            "basis, objective or optimiser options differ); run without --resume to start over"
        )
    return ds


@float64
def optimise(
    problem: AttackProblem,
    options: OptimiserOptions = OptimiserOptions(),
    *,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = False,
    on_iteration: Callable[[Iteration], None] | None = None,
    warm_start: np.ndarray | None = None,
) -> AttackSynthesis:
    """Run the restarts (see `synthesize_attack`) and replay the best attack. `warm_start`:
    restart 0 starts there (e.g. the best sinusoid fitted to the basis), the others at random."""
    start = time.perf_counter()
    recipe = dataclasses.asdict(options)
    if warm_start is not None:
        import hashlib

        recipe["warm_start"] = hashlib.sha256(
            np.ascontiguousarray(warm_start).tobytes()
        ).hexdigest()
    fingerprint = problem.fingerprint(recipe)
    path = None if checkpoint is None else Path(checkpoint)
    if resume and (path is None or not path.exists()):
        raise AttackError(f"resume: no checkpoint at {path} (nothing to resume)")
    if resume:
        assert path is not None
        state = _State.from_dataset(_read_checkpoint(path, fingerprint), options)
    else:
        state = _State(
            problem.shape,
            options,
            lambda rng: problem.basis.initial(rng, problem.reach, options.init_scale),
        )
        if warm_start is not None:
            state.z[0] = warm_start
        elif problem.stealth is not None:  # from no attack: feasible, whatever the detector
            state.z[0] = np.zeros(problem.shape)
    sense = problem.objective.sense

    def step(z):
        loss, grad, status, trace = problem.loss_and_grad(z)
        broke = first_failure(status, problem.rollout.ts)
        score = math.inf if broke is not None else float(-loss)  # penalised, if stealthy
        value = float(-loss) * sense
        if problem.stealth is not None:  # the history shows the objective itself
            value = float(problem.objective(trace))
            if broke is not None:  # breaking the formation wins only if nothing was seen
                statistic = jnp.nan_to_num(trace.statistic)
                seen = bool(jnp.any(statistic > problem.stealth.threshold))
                score = -float(problem.stealth.penalty(statistic)) if seen else math.inf
        return score, value, -grad, broke

    def save(state: _State) -> None:
        if path is not None:
            _write_checkpoint(path, state.to_dataset(problem, fingerprint))

    ascend(step, state, options, sense=sense, on_iteration=on_iteration, after_iteration=save)
    best_r = int(np.argmax(state.best_value))
    z_best = state.best_z[best_r]
    description = (
        f"worst-case attack found by phalanx attack: {problem.objective.describe()}"
        f" under {problem.budget.describe()} (base: {problem.base.name})"
    )
    check = None
    if problem.stealth is None:
        scn = problem.scenario(z_best, description=description)
        value, ds, failure = problem.replay(scn)
    else:
        description += f", undetected by its {problem.stealth.detector} detector"
        scn, value, ds, failure, check = undetected(problem, z_best, description)
    score = state.best_value[best_r]
    optimiser_value = math.nan if not math.isfinite(score) else float(score) * sense
    return AttackSynthesis(
        problem=problem,
        scenario=scn,
        z=z_best,
        value=value,
        optimiser_value=optimiser_value,
        failure=failure,
        dataset=ds,
        history=state.to_dataset(problem, fingerprint),
        best_restart=best_r,
        evaluations=int(state.done.sum()),
        seconds=time.perf_counter() - start,
        stealth=check,
    )


def synthesize_attack(
    scenario: Scenario | str | os.PathLike,
    *,
    objective: str | Callable[[Trace], Any] = "rms_e1",
    budget: str | dict | Budget = "v=1.0,omega=1.0",
    energy: float | None = None,
    band: float | None = None,
    links: str | tuple[Link, ...] | None = None,
    window: tuple[float, float] | None = None,
    objective_window: str | tuple[float, float] | None = None,
    follower: int | None = None,
    controller: str | None = None,
    basis: str = "spline",
    knot_spacing: float = 0.05,
    f_max: float | None = None,
    objective_options: dict | None = None,
    iterations: int = 30,
    restarts: int = 3,
    learning_rate: float = 0.15,
    init_scale: float = 0.5,
    seed: int = 0,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = False,
    progress: bool | Callable[[Iteration], None] = False,
    warm_start: str | np.ndarray | None = None,
    horizon: float | None = None,
    gradient: GradientOptions = DEFAULT_GRADIENT,
    stealthy: str | dict | None = None,
) -> AttackSynthesis:
    """The attack, within the attacker's reach and budget, that does the most damage by
    `objective`: gradient ascent (Adam) through the differentiable closed loop from
    `restarts` seeded starting points (docs/attacks.md).

    - `objective`: "rms_e1" (fleet mean of per-follower RMS e1), "rms_e2", "ise_e1", "ise_e2",
      "max_e1"/"max_e2" (a smooth max: power mean with p = objective_options["power"], 16),
      "exit_time" (the first time |e1| leaves objective_options["band"], 0.05 m; minimised),
      "min_distance" (a crash: the least clearance to any robot or obstacle, a soft minimum of
      width objective_options["softness"], 0.005 m; minimised; docs/safety.md),
      or fn(trace) -> scalar of your own (maximised; a `phalanx.attack` Trace), over
      `objective_window` ("10:80" or (10, 80); default the analysis window, t >= 10 s) for one
      `follower` (a robot id) or the fleet.
    - `budget`: an amplitude bound per field ("v=1.0,omega=1.0", or {"v": 1.0}); `energy`: a
      total of int a^2 dt over every channel; `band`: a band limit [Hz] (Fourier basis).
    - `links`: the attacker's links, "0,2->4" (a transmitter: all its links; default the
      scenario's attacked links); `window`: (t0, t1) when it may act (default the whole run).
    - `controller`: run every follower on this kind instead of the scenario's.
    - `basis`: "spline" (cubic B-splines every `knot_spacing` s, tanh-squashed) or "fourier"
      (harmonics of the window up to `f_max` or `band`).
    - `checkpoint`: a NetCDF file written after every iteration; `resume=True` continues it.
    - `progress`: True draws a bar (objective per iteration); a function gets each Iteration.
    - `warm_start`: "sinusoid" starts the first restart from the best sinusoid of the grid
      `phalanx attack` searches (12 frequencies x 4 phases, spline basis; the others start at
      random, and so does the first if that sinusoid breaks the formation), or the z to start
      it from (shape (channels, parameters)); None: every restart at random.
    - `horizon`: truncated backpropagation [s]: no gradient crosses a span of this length (for
      a chaotic loop, whose exact gradient grows without bound; docs/attacks.md). None: exact.
    - `stealthy`: the worst attack the on-board detector does not see (docs/detection.md): a
      detector kind (the scenario's own [detector] of that kind) or a [detector] table
      ({"kind": "cusum", "calibration": "cal.toml"}); its statistic is kept below the
      threshold by a penalty, and the found attack is replayed and, if it alarmed, scaled down
      until it raises none (`AttackSynthesis.stealth`).

    A scenario with `sim.control_rate` is attacked on its own digital loop: the gradient, the
    sinusoid grid and the replay all run the sampled-data engine.

    Returns an AttackSynthesis: the found attack as a complete scenario, its objective replayed
    as `phalanx run` replays the scenario, and the optimisation history."""
    problem = setup_problem(
        scenario,
        objective=objective,
        budget=budget,
        energy=energy,
        band=band,
        links=links,
        window=window,
        objective_window=objective_window,
        follower=follower,
        controller=controller,
        basis=basis,
        knot_spacing=knot_spacing,
        f_max=f_max,
        objective_options=objective_options,
        gradient=gradient,
        horizon=horizon,
        stealthy=stealthy,
    )
    options = OptimiserOptions(iterations, restarts, learning_rate, init_scale, seed)
    z0 = _warm_start(problem, warm_start)
    if callable(progress):
        return optimise(problem, options, checkpoint=checkpoint, resume=resume,
                        on_iteration=progress, warm_start=z0)  # fmt: skip
    with iteration_bar(problem, options, bool(progress)) as on_iteration:
        return optimise(problem, options, checkpoint=checkpoint, resume=resume,
                        on_iteration=on_iteration, warm_start=z0)  # fmt: skip


@float64  # the sinusoid grid simulates: in float64, as the synthesis itself
def _warm_start(problem: AttackProblem, warm_start: str | np.ndarray | None) -> np.ndarray | None:
    """The first restart's z of `synthesize_attack(warm_start=...)`."""
    if warm_start is None:
        return None
    if isinstance(warm_start, str):
        if warm_start != "sinusoid":
            raise AttackError(f"warm_start: unknown {warm_start!r}; 'sinusoid', an array or None")
        if not isinstance(problem.basis, SplineBasis):
            raise AttackError("warm_start='sinusoid' needs the spline basis (basis='spline')")
        from ._baselines import best_sinusoid, warm_start_from

        return warm_start_from(problem, best_sinusoid(problem))
    z = np.asarray(warm_start, dtype=float)
    if z.shape != problem.shape or not np.all(np.isfinite(z)):
        raise AttackError(
            f"warm_start: expected finite numbers of shape {problem.shape} (channels, "
            f"parameters), got shape {z.shape}"
        )
    return z


class iteration_bar:
    """A rich bar over restarts x iterations showing the objective (stderr)."""

    def __init__(self, problem: AttackProblem, options: OptimiserOptions, show: bool):
        self.show, self.total = show, options.restarts * options.iterations
        self.unit = problem.objective.unit
        self.name = problem.base.name

    def __enter__(self) -> Callable[[Iteration], None]:
        if not self.show:
            return lambda it: None
        from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
        from rich.progress import Progress as RichProgress

        from .._progress import stderr_console

        self.bar = RichProgress(  # the long status last: a narrow terminal cuts only it
            TextColumn("[bold]{task.description}"),
            BarColumn(bar_width=20),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TextColumn("{task.fields[status]}"),
            console=stderr_console(),
        )
        self.bar.__enter__()
        self.task = self.bar.add_task(
            f"attack on {self.name}",
            total=self.total,
            status="(compiling the gradient on first use)",
        )

        def update(it: Iteration) -> None:
            now = f"broke at {it.broke_at:.2f} s" if it.broke_at is not None else f"{it.value:.5g}"
            self.bar.update(
                self.task,
                completed=self.bar.tasks[0].completed + 1,
                status=f"restart {it.restart + 1}: {now} {self.unit} (best {it.best:.5g})",
            )

        return update

    def __exit__(self, *exc):
        if self.show:
            self.bar.__exit__(*exc)
        return False
