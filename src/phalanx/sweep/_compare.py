"""`phalanx compare`: the same scenario (same seed, same attack and disturbance realisation)
run once per controller kind, every follower switched to that kind: a one-axis sweep over
`controller`, each run simulated in this process with its full result kept.

    DIR/<kind>/result.nc, DIR/<kind>/scenario.toml   each run (re-runnable bit for bit)
    DIR/metrics.csv                                  one row per controller x follower, plus
                                                     formation rows robot = "mean", "max"
    DIR/compare_*.png                                overlays (io/_compare_figures.py)
    DIR/report.md                                    tables, figure links, measured findings

Nothing here knows a controller's internals: the tables and the report read results only
(analysis/_report.py).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import xarray as xr

from .. import _registry
from .._config import float64
from .._errors import Problem, ScenarioError, SimulationError
from .._progress import group_bars
from ..analysis._report import findings, metrics_frame, report_markdown
from ..io._results import save
from ..scenario._load import load_scenario
from ..scenario._problems import did_you_mean
from ..scenario._schema import Scenario
from ._spec import SweepPlan, plan_grid, run_scenario

DEFAULT_CONTROLLERS = ("secure", "dsc-rbfn", "kinematic", "exact-model", "sliding-mode")


@dataclass(frozen=True)
class Comparison:
    """What `compare` measured: each controller's result, the metrics table (metrics.csv), the
    findings paragraph and report.md's text, and the files written (none without `out`)."""

    results: dict[str, xr.Dataset]
    frame: pd.DataFrame
    findings: str
    report_markdown: str
    figures: list[Path]
    report: Path | None
    csv: Path | None


def controller_plan(scenario: Scenario, kinds: Sequence[str]) -> SweepPlan:
    """The one-axis sweep of a comparison: `controller` = each kind with its defaults (the
    scenario-wide table replaced), every robot's own controller table cleared."""
    known = _registry.controllers.names()
    unknown = [k for k in kinds if k not in known]
    if not kinds or unknown or len(set(kinds)) != len(kinds):
        what = (
            "no controller given"
            if not kinds
            else "a kind is listed twice"
            if not unknown
            else "; ".join(f"unknown kind {k!r}{did_you_mean(k, known)}" for k in unknown)
        )
        raise ScenarioError(
            scenario._source, [Problem("controller", f"{what} (known: {', '.join(known)})")]
        )
    clear = [f"robots[{k}].controller={{}}" for k, r in enumerate(scenario.robots) if r.controller]
    return plan_grid(
        scenario, {"controller": [{"kind": k} for k in kinds]}, set=clear, name=scenario.name
    )


@float64
def compare(
    scenario: Scenario | str | os.PathLike,
    controllers: Sequence[str] = DEFAULT_CONTROLLERS,
    *,
    out: str | os.PathLike | None = None,
    t_start: float = 10.0,
    figures: bool = True,
    progress: bool | Callable[[str, float], None] = False,
) -> Comparison:
    """Run `scenario` once per controller kind (same seed, attacks and disturbances; every
    follower on that kind with its defaults) and measure them against each other.

    Every run is validated before any is simulated. A run that stops early is kept with
    status "failed" (its samples up to then) and the others go on. With `out`, writes each run
    (`<kind>/result.nc`, `<kind>/scenario.toml`), metrics.csv, the overlay figures and
    report.md there. `progress=True` shows one bar per controller on stderr."""
    scn = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    kinds = list(controllers)
    plan = controller_plan(scn, kinds)
    folder = Path(out) if out is not None else None
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
    results: dict[str, xr.Dataset] = {}
    with group_bars(kinds, progress) as (on_start, on_progress):
        for run, kind in enumerate(kinds):
            on_start(kind)
            results[kind] = _run(
                run_scenario(plan, run), kind, folder, lambda f, k=kind: on_progress(k, f)
            )
    frame = metrics_frame(results, t_start=t_start)
    text = findings(results, frame, t_start)
    figs: list[Path] = []
    csv = report = None
    if folder is not None:
        csv = folder / "metrics.csv"
        frame.to_csv(csv, index=False)
        if figures:
            from ..io._compare_figures import write_compare_figures

            figs = write_compare_figures(results, folder)
    markdown = report_markdown(scn.name, results, frame, figs, text, t_start)
    if folder is not None:
        report = folder / "report.md"
        report.write_text(markdown)
    return Comparison(results, frame, text, markdown, figs, report, csv)


def _run(scn: Scenario, kind: str, folder: Path | None, on_progress) -> xr.Dataset:
    """One controller's run (its result with status "failed" if it stopped early), written to
    folder/<kind>/ when there is a folder."""
    from .._simulation import build, simulate

    built = build(scn)
    if folder is not None:
        (folder / kind).mkdir(parents=True, exist_ok=True)
        (folder / kind / "scenario.toml").write_text(scn.to_toml())
    try:
        ds = simulate(built, progress=on_progress)
    except SimulationError as exc:
        ds = exc.dataset
    if folder is not None:
        save(ds, folder / kind / "result.nc")
    return ds
