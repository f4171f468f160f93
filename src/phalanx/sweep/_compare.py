"""`phalanx compare`: the same scenario (same seed, same attack and disturbance realisation)
run once per controller kind, every follower switched to that kind (the scenario's own gains for
its own kind, the defaults for the others): a one-axis sweep over `controller`, each run
simulated in this process with its full result kept, all measured over one analysis window.

    DIR/<kind>/result.nc, DIR/<kind>/scenario.toml   each run (re-runnable bit for bit)
    DIR/metrics.csv                                  one row per controller x follower, plus
                                                     formation rows robot = "mean", "max"
    DIR/compare_*.png (or .pdf, .svg)                overlays (io/_compare_figures.py)
    DIR/report.md                                    tables, figure links, measured findings

The folder is written as one unit (io/_folder.py): it holds the earlier comparison until
every file of this one is written, then switches over.

Nothing here knows a controller's internals: the tables and the report read results only
(analysis/_report.py).
"""

from __future__ import annotations

import os
import shutil
import signal
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd
import xarray as xr

from .. import _registry
from .._config import float64
from .._errors import Problem, ScenarioError, SimulationError
from .._progress import group_bars
from ..analysis._metrics import Window, WindowSpec, window_in_span
from ..analysis._report import findings, metrics_frame, report_markdown
from ..io._atomic import OutputError, write_text
from ..io._folder import OutputFolder
from ..io._interrupt import Interrupted, received, stopped_by_signal
from ..io._results import interrupted_result, save
from ..scenario._load import load_scenario
from ..scenario._problems import did_you_mean
from ..scenario._schema import Scenario
from ._spec import SweepPlan, plan_grid, run_scenario

if TYPE_CHECKING:
    from ..io._figures import FigureOptions

DEFAULT_CONTROLLERS = ("secure", "dsc-rbfn", "kinematic", "exact-model", "sliding-mode")


@dataclass(frozen=True)
class Comparison:
    """What `compare` measured: each controller's result, the metrics table (metrics.csv), the
    findings paragraph and report.md's text, the files written (none without `out`), and
    the analysis window of the tracking and chattering metrics (its description says how it
    was chosen, for a title)."""

    results: dict[str, xr.Dataset]
    frame: pd.DataFrame
    findings: str
    report_markdown: str
    figures: list[Path]
    report: Path | None
    csv: Path | None
    window: Window


def controller_table(scenario: Scenario, kind: str) -> dict:
    """The [controller] table of the run of `kind`: the scenario's own for its own kind (its
    gains are what the user tuned: a comparison must not swap in the defaults), the kind's
    defaults for any other."""
    own = scenario.controller
    if own.kind == kind:
        return own.model_dump(mode="json", by_alias=True, exclude_none=True)
    return {"kind": kind}


def controller_plan(scenario: Scenario, kinds: Sequence[str]) -> SweepPlan:
    """The one-axis sweep of a comparison: `controller` = each kind (controller_table: the
    scenario's own table for its kind, the defaults for the others), every robot's own
    controller table cleared."""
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
        scenario,
        {"controller": [controller_table(scenario, k) for k in kinds]},
        set=clear,
        name=scenario.name,
    )


@float64
def compare(
    scenario: Scenario | str | os.PathLike,
    controllers: Sequence[str] = DEFAULT_CONTROLLERS,
    *,
    out: str | os.PathLike | None = None,
    t_start: float | None = None,
    window: WindowSpec = None,
    figures: bool = True,
    figure_options: FigureOptions | None = None,
    progress: bool | Callable[[str, float], None] = False,
) -> Comparison:
    """Run `scenario` once per controller kind (same seed, attacks and disturbances; every
    follower on that kind: with the scenario's own [controller] table for its own kind, the
    kind's defaults for the others) and measure them against each other.

    Every run is validated before any is simulated, and so is `window`, the analysis window
    of the tracking and chattering metrics (as for `phalanx.metrics`: None for the paper's
    t >= 10 s on a run of at least 20 s, else the second half of the run; "10:80", (10, 80);
    or the older t_start, t >= t_start); a bad window raises ResultError. A run that stops
    early is kept with status "failed" (its samples up to then) and the others go on. With
    `out`, writes each run (`<kind>/result.nc`, `<kind>/scenario.toml`), metrics.csv, the
    overlay figures (`figure_options`: format, dpi, style) and report.md there, as one unit
    (io/_folder.py): the folder keeps the earlier comparison until all are written. Ctrl-C
    (or a signal the CLI turns into one) stops the comparison: the runs that finished and the
    interrupted one's samples are kept in `out`, marked interrupted, and Interrupted (a
    KeyboardInterrupt) is raised with a note saying so.
    `progress=True` shows one bar per controller on stderr. Metrics the data cannot determine
    emit a MetricWarning each."""
    scn = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    kinds = list(controllers)
    plan = controller_plan(scn, kinds)
    if t_start is not None and window is not None:
        raise TypeError("give the analysis window as window= or t_start=, not both")
    # one window for every run, from the scenario's horizon (a run that fails keeps it)
    win = window_in_span(0.0, scn.sim.t_final, window if t_start is None else (t_start, None))
    if out is None:
        results = _run_all(plan, kinds, None, progress)
        frame = metrics_frame(results, window=win)
        text = findings(results, frame, win)
        markdown = report_markdown(scn.name, results, frame, [], text, win)
        return Comparison(results, frame, text, markdown, [], None, None, win)
    folder = Path(out)
    with OutputFolder(folder, "compare") as unit:
        try:
            return _compare_into(unit, scn, plan, kinds, win, figures, figure_options, progress)
        except KeyboardInterrupt as exc:
            raise _keep_interrupted(unit, kinds, exc) from None


def _compare_into(
    unit: OutputFolder,
    scn: Scenario,
    plan: SweepPlan,
    kinds: list[str],
    win: Window,
    figures: bool,
    figure_options: FigureOptions | None,
    progress: bool | Callable[[str, float], None],
) -> Comparison:
    """The comparison written into the staging folder of `unit`, then committed: the output
    folder switches from the earlier comparison to this one as a unit (io/_folder.py)."""
    stage = unit.staging
    results = _run_all(plan, kinds, stage, progress)
    frame = metrics_frame(results, window=win)
    text = findings(results, frame, win)
    write_text(stage / "metrics.csv", frame.to_csv(index=False))
    figs: list[Path] = []
    if figures:
        from ..io._compare_figures import write_compare_figures

        figs = write_compare_figures(results, stage, options=figure_options)
    markdown = report_markdown(scn.name, results, frame, figs, text, win)
    write_text(stage / "report.md", markdown)
    failed = any(ds.attrs.get("status") != "ok" for ds in results.values())
    unit.commit(status="failed" if failed else "ok")
    final = [unit.folder / p.relative_to(stage) for p in figs]
    return Comparison(
        results, frame, text, markdown, final, unit.folder / "report.md",
        unit.folder / "metrics.csv", win,
    )  # fmt: skip


def _run_all(
    plan: SweepPlan,
    kinds: list[str],
    stage: Path | None,
    progress: bool | Callable[[str, float], None],
) -> dict[str, xr.Dataset]:
    """Every controller's run, in order; Interrupted as soon as one was stopped by a signal
    (its samples so far are kept, in `stage` too)."""
    results: dict[str, xr.Dataset] = {}
    with group_bars(kinds, progress) as (on_start, on_progress):
        for run, kind in enumerate(kinds):
            on_start(kind)
            results[kind] = _run(
                run_scenario(plan, run), kind, stage, lambda f, k=kind: on_progress(k, f)
            )
            if stopped_by_signal(results[kind]):
                raise Interrupted(received() or signal.SIGINT)
    return results


def _keep_interrupted(unit: OutputFolder, kinds: list[str], exc: KeyboardInterrupt) -> Interrupted:
    """After Ctrl-C or SIGTERM: commit the runs written so far (the interrupted one with its
    samples up to then, status "failed"), marked "interrupted" in the manifest; the tables,
    figures and report of a comparison that did not finish are not kept."""
    signum = getattr(exc, "signum", None) or received() or signal.SIGINT
    stage = unit.staging
    done = [k for k in kinds if (stage / k / "result.nc").is_file()]
    for k in kinds:  # a run folder without its result (interrupted before it was saved)
        if k not in done and (stage / k).is_dir():
            shutil.rmtree(stage / k, ignore_errors=True)
    for name in ("metrics.csv", "report.md", *(p.name for p in stage.glob("compare_*"))):
        (stage / name).unlink(missing_ok=True)
    if not done:
        return Interrupted(signum, f"no run finished; {unit.unchanged()}")
    note = (
        f"the runs of {', '.join(done)} are in {unit.folder} (an interrupted run: its samples "
        "so far, status failed); no metrics.csv, report.md or figures"
    )
    try:
        unit.commit(status="interrupted", note=note)
    except (OutputError, Interrupted):
        return Interrupted(signum, f"nothing kept; {unit.unchanged()}")
    return Interrupted(signum, note)


def _run(scn: Scenario, kind: str, folder: Path | None, on_progress) -> xr.Dataset:
    """One controller's run (its result with status "failed" if it stopped early), written to
    folder/<kind>/ when there is a folder."""
    from .._simulation import build, simulate

    built = build(scn)
    if folder is not None:
        (folder / kind).mkdir(parents=True, exist_ok=True)
        write_text(folder / kind / "scenario.toml", scn.to_toml())
    try:
        ds = simulate(built, progress=on_progress)
    except SimulationError as exc:
        ds = exc.dataset
    except KeyboardInterrupt as exc:  # keep the samples so far, then stop the comparison
        partial = interrupted_result(exc, built)
        if folder is not None and partial is not None:
            save(partial, folder / kind / "result.nc")
        raise
    if folder is not None:
        save(ds, folder / kind / "result.nc")
    return ds
