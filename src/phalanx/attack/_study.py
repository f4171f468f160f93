"""The comparison that `phalanx attack` always reports: per controller, the found attack
against the best sinusoid of the same budget, random search with as many simulations, and the
scenario's own attack, each scored by the same objective; and the files that say so."""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import numpy as np
import pandas as pd
import xarray as xr

from .._config import float64
from ._baselines import Baseline, best_sinusoid, random_search, warm_start_from
from ._problem import AttackProblem
from ._synthesize import AttackSynthesis, Iteration, OptimiserOptions, iteration_bar, optimise


@dataclasses.dataclass(frozen=True, eq=False)
class ControllerStudy:
    kind: str
    synthesis: AttackSynthesis
    sinusoid: Baseline
    random: Baseline
    own: Baseline  # the scenario's own attack
    datasets: dict[str, xr.Dataset]  # "found", "best sinusoid", "scenario" -> its run

    def rows(self) -> list[dict]:
        s = self.synthesis
        obj = s.objective
        found = s.value

        def ratio(v):
            if found is None or v is None or v == 0:
                return math.nan
            return found / v if obj.sense > 0 else v / found

        return [
            {
                "controller": self.kind,
                "attack": "found (synthesis)",
                "objective": found,
                "broke_at": _broke_time(s.dataset) if found is None else None,
                "found / this": 1.0,
                "detail": f"best of {s.history.sizes['restart']} restarts, "
                f"{s.evaluations} gradient evaluations",
            },
            *(
                {
                    "controller": self.kind,
                    "attack": b.name,
                    "objective": b.value,
                    "broke_at": b.broke_at,
                    "found / this": ratio(b.value),
                    "detail": b.detail,
                }
                for b in (self.sinusoid, self.random, self.own)
            ),
        ]


def _broke_time(ds: xr.Dataset) -> float | None:
    return float(ds.time[-1]) if ds.attrs.get("status") == "failed" else None


@float64
def study(
    problem_for: Callable[[str], AttackProblem],
    controllers: Sequence[str],
    options: OptimiserOptions,
    *,
    out: Path | None = None,
    resume: bool = False,
    sine_frequencies: int = 12,
    sine_phases: int = 4,
    sine_band: tuple[float, float] = (0.02, 5.0),
    random_samples: int | None = None,
    progress: bool = False,
    on_iteration: Callable[[str, Iteration], None] | None = None,
    warm_start: bool = True,
) -> list[ControllerStudy]:
    """For each controller kind: `problem_for(kind)` (an AttackProblem), the baselines and the
    synthesis, whose first restart starts from the best sinusoid fitted to the spline basis
    (`warm_start`), so that the search begins where the grid ended. With `out`, each
    controller's checkpoint is OUT/KIND/checkpoint.nc."""
    from .._progress import stderr_console

    results = []
    for kind in controllers:
        problem = problem_for(kind)
        checkpoint = None
        if out is not None:
            (out / kind).mkdir(parents=True, exist_ok=True)
            checkpoint = out / kind / "checkpoint.nc"
        resume_this = resume and checkpoint is not None and checkpoint.exists()
        if progress:
            stderr_console().print(f"[bold]{kind}[/]: {problem.objective.describe()}")
        with _count_bar(f"{kind}: sinusoid grid", sine_frequencies * sine_phases,
                        progress) as step:  # fmt: skip
            sinusoid = best_sinusoid(problem, sine_frequencies, sine_phases, sine_band,
                                     on_step=step)  # fmt: skip
        # a stealthy attack starts from no attack (optimise), which no detector sees
        warm = warm_start_from(problem, sinusoid) if warm_start and not problem.stealth else None
        with iteration_bar(problem, options, progress) as bar:
            callback = bar if on_iteration is None else (lambda it, k=kind: on_iteration(k, it))
            synthesis = optimise(problem, options, checkpoint=checkpoint, resume=resume_this,
                                 on_iteration=callback, warm_start=warm)  # fmt: skip
        n_random = random_samples if random_samples is not None else synthesis.evaluations
        with _count_bar(f"{kind}: random search", n_random, progress) as step:
            random, _ = random_search(problem, n_random, options.seed, on_step=step)
        with _count_bar(f"{kind}: the scenario's attack", 1, progress) as step:
            own_value, own_ds, _ = problem.replay(problem.original)
            step()
        own = Baseline(
            "scenario's attack",
            own_value,
            _broke_time(own_ds),
            "the scenario's own [[attacks]]",
            np.array([own_value or np.nan]),
        )
        sine_ds = _sinusoid_run(problem, sinusoid)
        datasets = {"found": synthesis.dataset, "best sinusoid": sine_ds, "scenario": own_ds}
        results.append(ControllerStudy(kind, synthesis, sinusoid, random, own, datasets))
    return results


def _frequency_phase(sinusoid: Baseline) -> tuple[float, float]:
    return sinusoid.frequency, sinusoid.phase


def _sinusoid_run(problem, sinusoid: Baseline) -> xr.Dataset:
    """The best sinusoid as a scenario, simulated (for the figures)."""
    from ._baselines import PAIRED_PHASE, sinusoid_amplitudes

    frequency, phase = _frequency_phase(sinusoid)
    tables = [
        {
            "kind": "sine",
            "amplitude": a,
            "frequency": frequency,
            "phase": phase + PAIRED_PHASE[c.field],
            "start": problem.reach.t_start,
            "end": problem.reach.t_end,
        }
        for a, c in zip(sinusoid_amplitudes(problem), problem.reach.channels, strict=True)
    ]
    _, ds, _ = problem.replay(problem.scenario_of_tables(tables))
    return ds


class _count_bar:
    def __init__(self, name: str, total: int, show: bool):
        self.name, self.total, self.show = name, total, show

    def __enter__(self) -> Callable[[], None]:
        if not self.show:
            return lambda: None
        from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
        from rich.progress import Progress as RichProgress

        from .._progress import stderr_console

        self.bar = RichProgress(
            TextColumn("[bold]{task.description}"),
            BarColumn(bar_width=20),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=stderr_console(),
        )
        self.bar.__enter__()
        task = self.bar.add_task(self.name, total=self.total)
        return lambda: self.bar.advance(task)

    def __exit__(self, *exc):
        if self.show:
            self.bar.__exit__(*exc)
        return False


def comparison_table(studies: Sequence[ControllerStudy]) -> pd.DataFrame:
    return pd.DataFrame([row for s in studies for row in s.rows()])


def attack_profile(synthesis: AttackSynthesis, turn: tuple[float, float] | None = None) -> dict:
    """What the found attack looks like, per channel: RMS level / bound, the fraction of time
    within 5 % of the bound (bang-bang), the dominant frequency and the share of power below
    0.2 Hz; and the RMS level inside the leader's turn against outside it."""
    ds = synthesis.dataset
    reach, budget = synthesis.problem.reach, synthesis.problem.budget
    t = ds.time.values
    inside = (t >= reach.t_start) & (t < reach.t_end)
    out = {}
    for channel, sig in zip(reach.channels, synthesis.problem.signals(synthesis.z), strict=True):
        a = np.asarray(jax.vmap(sig)(t[inside]))
        bound = budget.amplitude[channel.field] or float(np.max(np.abs(a))) or 1.0
        spec = np.abs(np.fft.rfft(a - a.mean())) ** 2
        freqs = np.fft.rfftfreq(len(a), d=float(t[1] - t[0]))
        total = spec.sum() or 1.0
        row = {
            "rms / bound": float(np.sqrt(np.mean(a * a)) / bound),
            "mean / bound": float(np.mean(a) / bound),
            "time near bound": float(np.mean(np.abs(a) > 0.95 * bound)),
            "dominant Hz": float(freqs[1:][np.argmax(spec[1:])]) if len(spec) > 1 else 0.0,
            "power < 0.2 Hz": float(spec[freqs < 0.2].sum() / total),
        }
        tt = t[inside]
        if turn is not None and (tt >= turn[0]).any() and ((tt < turn[0]) | (tt >= turn[1])).any():
            in_turn = (tt >= turn[0]) & (tt < turn[1])  # the leader turns: omega != 0
            row["rms in turn / outside"] = float(
                np.sqrt(np.mean(a[in_turn] ** 2)) / max(np.sqrt(np.mean(a[~in_turn] ** 2)), 1e-12)
            )
        out[channel.label] = row
    return out


def copy_first(out: Path, kind: str) -> None:
    """OUT/attack.toml and OUT/attack.nc: the first controller's (what the README replays)."""
    for name in ("attack.toml", "attack.nc"):
        shutil.copyfile(out / kind / name, out / name)


def write_history(path: str | os.PathLike, synthesis: AttackSynthesis) -> None:
    from ..io._atomic import atomic_path

    ds = synthesis.history.copy()
    ds.attrs.update(
        value=np.nan if synthesis.value is None else synthesis.value,
        optimiser_value=synthesis.optimiser_value,
        best_restart=synthesis.best_restart,
        evaluations=synthesis.evaluations,
        seconds=synthesis.seconds,
        failure=synthesis.failure or "",
    )
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine="h5netcdf")
