"""CLI commands `sweep`, `sweeps`, `summary`, `replay` (thin layers over phalanx.run_sweep,
bundled_sweeps, summarize_sweep and replay); `register(app, command)` adds them to the typer app.

Bad input gives an error and exit code 2, never a traceback (a sweep file's problems are all
listed, one per line, by `_common.one_line`); a sweep with failed runs still exits 0 (the
failures are data, stored with their messages); chunks that could not be computed (a task that
failed on every retry) give exit code 1 and are computed by `--resume`. Ctrl-C or SIGTERM
stops a sweep with one line saying how many runs are complete and how to continue (the CLI's
guard gives the exit code, 130 / 143). Every table cell goes
through rich's `escape`: a unit such as `[m]` would otherwise be read as a markup tag and
vanish.
"""

from __future__ import annotations

import json
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.markup import escape
from rich.table import Table

from ._common import console, err_console, fail, reports_errors, say_warning

if TYPE_CHECKING:
    import pandas as pd

    from ..sweep._runner import SweepEstimate
    from ..sweep._spec import SweepPlan
    from ..sweep._summary import SweepSummary


def sweep(
    sweep_file: Annotated[
        str,
        typer.Argument(
            help="A sweep file (TOML, see docs/sweeps.md) or a bundled sweep's name "
            "(`phalanx sweeps` lists them).",
            show_default=False,
        ),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="The sweep store (a folder).")] = Path(
        "runs/sweep"
    ),
    resume: Annotated[
        bool, typer.Option("--resume", help="Continue an interrupted sweep in --out.")
    ] = False,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="Override a value of the base scenario, key=value as for `phalanx run`, "
            "after the sweep file's own `set`. Repeatable.",
        ),
    ] = None,
    dry_run: Annotated[
        bool,
        typer.Option(
            "--dry-run",
            help="Check everything, print the plan (cells, runs, estimated time) and exit; "
            "nothing is run or written.",
        ),
    ] = False,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler", help="Address of an existing dask scheduler, e.g. tcp://host:8786."
        ),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers",
            min=0,
            help="Worker processes of the local cluster (default: all cores); 0 runs in this "
            "process without dask.",
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Run every run of a sweep (grid x random samples) and store metrics and traces in a Zarr
    store, chunk by chunk; --resume continues after an interruption."""
    import phalanx as px

    from ..sweep._runner import check_scheduler_address, estimate_sweep
    from ..sweep._spec import bundled_sweep_names, unknown_sweep_message

    if not Path(sweep_file).exists() and sweep_file not in (bundled := bundled_sweep_names()):
        raise fail(f"{sweep_file!r}: {unknown_sweep_message(sweep_file, bundled)}")
    if scheduler is not None:
        check_scheduler_address(scheduler)  # before the plan is loaded (seconds): a typo is quick
    try:
        plan = px.load_sweep(sweep_file, set=set_ or [])
        if dry_run:
            est = estimate_sweep(plan, out, resume=resume, scheduler=scheduler, workers=workers)
            _print_plan(plan, out, est)
            return
        report = px.run_sweep(
            plan, out, resume=resume, scheduler=scheduler, workers=workers, progress=not quiet
        )
    except OSError as exc:
        raise fail(f"{str(out)!r}: {exc}") from None
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM/SIGHUP as the CLI's guard raises them
        from ..io._interrupt import Interrupted, received

        # the guard (reports_errors) prints the line and exits with 128 + the signal; the
        # signal is the one received, whatever became of the exception on its way here
        signum = getattr(exc, "signum", None) or received() or signal.SIGINT
        raise Interrupted(signum, _interrupt_note(sweep_file, out, set_ or [])) from None
    for line in report.repaired:
        err_console.print(f"warning: {line}", highlight=False, markup=False)
    console.print(
        f"{plan.spec.name}: {report.done_before + report.computed}/{report.n_runs} runs in "
        f"{out} ({report.computed} now, {report.failed} of them failed; "
        f"{report.seconds:.1f} s)",
        highlight=False,
        markup=False,
    )
    if report.task_errors:
        for e in report.task_errors:
            err_console.print(f"task error: {e}", highlight=False, markup=False)
        raise fail(
            f"{len(report.task_errors)} chunk(s) could not be computed; run again with --resume",
            1,
        )


def _interrupt_note(sweep_file: str, out: Path, set_: list[str]) -> str:
    """What an interrupted sweep kept: the complete runs (by the manifest) and how to go on."""
    import shlex

    from ..sweep import _store as store

    sets = [a for s in set_ for a in ("--set", s)]
    again = shlex.join(["phalanx", "sweep", str(sweep_file), "--out", str(out), *sets, "--resume"])
    if not store.is_store(out):
        return f"no store was written in {str(out)!r}"
    try:
        n_runs = store.read_attrs(out).get("n_runs", "?")
        done = len(store.complete_runs(out))
    except (store.StoreError, OSError):
        return f"{str(out)!r} was not completely created; `{again}` starts it again"
    return f"{done}/{n_runs} runs are complete in {str(out)!r}; `{again}` continues"


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def _print_plan(plan: SweepPlan, out: Path, est: SweepEstimate) -> None:
    """The dry run's plan on stdout."""
    spec = plan.spec
    lines = [
        f"{spec.name}: {est.n_cells} grid cell(s) x {est.samples} sample(s) = {est.n_runs} "
        f"run(s) in {est.n_chunks} chunk(s) of up to {spec.chunk_size}",
    ]
    for axis, (key, dim) in enumerate(zip(plan.grid_keys, plan.grid_dims, strict=True)):
        values = ", ".join(str(v) for v in plan.grid_coordinate(axis).tolist())
        lines.append(f"  grid axis {key} (store dim {dim}): {values}")
    if plan.inputs:
        how = "paired: the same draws in every cell" if spec.paired else "per run"
        lines.append(f"  random: {len(plan.inputs)} input(s) from {len(spec.random)} key(s), {how}")
    if plan.extra_set:
        lines.append(f"  --set on the base scenario: {', '.join(plan.extra_set)}")
    if est.store_state == "resume":
        lines.append(
            f"  store {out}: resume, {est.done_runs} of {est.n_runs} run(s) done, "
            f"{est.to_compute} to compute"
        )
    else:
        lines.append(f"  store {out}: new")
    if est.wall_seconds is not None:
        lines.append(
            f"  estimated time: {_duration(est.wall_seconds)} on {est.workers} worker(s) "
            f"({est.core_seconds:.0f} core-seconds)"
        )
    else:
        lines.append(
            f"  estimated time: {est.core_seconds:.0f} core-seconds, divided by the cluster's "
            "workers"
        )
    lines.append(f"  ({est.model})")
    lines.append("dry run: nothing was run or written")
    for line in lines:
        console.print(line, highlight=False, markup=False)


def summary(
    store_path: Annotated[Path, typer.Argument(help="A sweep store written by `phalanx sweep`.")],
    figures: Annotated[
        Path | None,
        typer.Option("--figures", help="Folder for the figures (default: STORE/summary)."),
    ] = None,
    per_follower: Annotated[
        bool, typer.Option("--per-follower", help="One row per follower instead of the mean.")
    ] = False,
    csv: Annotated[
        Path | None, typer.Option("--csv", help="Also write the table as CSV to this file.")
    ] = None,
    as_json: Annotated[
        bool,
        typer.Option("--json", help="Print the tables as JSON on stdout (messages go to stderr)."),
    ] = False,
    fmt: Annotated[
        str, typer.Option("--format", help="File type of the figures: png, pdf or svg.")
    ] = "png",
    dpi: Annotated[int, typer.Option("--dpi", help="Raster resolution of the figures [dpi].")] = (
        120
    ),
    style: Annotated[
        str,
        typer.Option(
            "--style", help="paper (one column wide, serif, no title) or screen (larger, titled)."
        ),
    ] = "paper",
) -> None:
    """Means with 95 % confidence intervals (Student t) of every stored metric per grid cell,
    failure rates, histograms of rms_e1 / rms_e2 per grid cell, a metric-versus-parameter plot
    per numeric grid axis, and the random inputs that drive the metrics (Spearman rho,
    circular-linear R for phases; significant ones per cell after Bonferroni printed, every
    pair in FIGURES/drivers.csv)."""
    import phalanx as px

    from ..io._figures import FigureOptions

    options = FigureOptions(format=fmt, dpi=dpi, style=style)  # type: ignore[arg-type]
    s = px.summarize_sweep(
        store_path,
        per_follower=per_follower,
        out=figures or store_path / "summary",
        figures=options,
    )
    if csv is not None:
        s.table.to_csv(csv, index=False)
    if as_json:
        sys.stdout.write(json.dumps(summary_json(s), indent=2) + "\n")
        messages = err_console
    else:
        _print_summary(s)
        messages = console
    messages.print("wrote: " + ", ".join(str(p) for p in s.written), highlight=False, markup=False)


def _records(df: pd.DataFrame) -> list[dict]:
    """Rows as JSON objects: numbers at full precision, NaN as null."""
    return [{str(k): _plain(v) for k, v in row.items()} for row in df.to_dict(orient="records")]


def _plain(value: object) -> object:
    value = value.item() if hasattr(value, "item") else value  # numpy scalars
    return None if isinstance(value, float) and value != value else value


def summary_json(s: SweepSummary) -> dict:
    """What `summary` prints, as one JSON document."""
    return {
        "name": s.name,
        "runs": s.n_runs,
        "completed": s.n_done,
        "per_follower": s.per_follower,
        "table": _records(s.table),
        "failures": _records(s.failures),
        "strongest_drivers": _records(s.strongest),
        "driver_notes": s.notes,
        "window": s.window,
        "missing_values": s.missing,
        "written": [str(p) for p in s.written],
    }


def _table(title: str, columns: list[str], right: tuple[str, ...]) -> Table:
    table = Table(title=escape(title), title_justify="left")
    for c in columns:
        # on a narrow terminal labels and numbers wrap (fold), never lose characters
        table.add_column(escape(c), justify="right" if c in right else "left", overflow="fold")
    return table


def _row(table: Table, *cells: object) -> None:
    table.add_row(*(escape(str(c)) for c in cells))


def _mean_text(n: int, mean: float) -> str:
    return "no value" if n == 0 else f"{mean:.5g}"


def _ci_text(n: int, low: float, high: float) -> str:
    """The interval, or why there is none: never a bare nan."""
    if n == 0:
        return "-"
    if n == 1:
        return "- (one run)"
    return f"[{low:.5g}, {high:.5g}]"


def _print_summary(s: SweepSummary) -> None:
    title = (
        f"{s.name}: {s.n_done}/{s.n_runs} runs; mean and 95 % CI "
        f"(Student t) over ok runs{'' if s.per_follower else ' of the fleet-mean per run'}; "
        f"windowed metrics over {s.window}"
    )
    numbers = ("follower", "n", "failed", "mean", "95 % CI")
    table = _table(title, ["grid", "follower", "metric [unit]", *numbers[1:]], numbers)
    for r in s.table.itertuples():
        _row(
            table, r.grid, r.follower, r.metric + (f" [{r.unit}]" if r.unit != "1" else ""), r.n,
            f"{r.failed}/{r.runs}" + ("" if r.runs == 0 else f" ({100 * r.failure_rate:.1f} %)"),
            _mean_text(r.n, r.mean), _ci_text(r.n, r.ci95_low, r.ci95_high),
        )  # fmt: skip
    console.print(table)
    for line in s.missing:
        say_warning(line)
    if len(s.failures):
        console.print(f"{len(s.failures)} failed run(s), e.g.:", highlight=False)
        for r in s.failures.head(5).itertuples():
            console.print(f"  run {int(r.run)}: {r.error}", highlight=False, markup=False)
    for note in s.notes:
        console.print(f"drivers: {note}", highlight=False, markup=False)
    if s.drivers.empty:
        return
    if s.strongest.empty:
        console.print(
            "drivers: no random input passes the Bonferroni threshold of any grid cell "
            f"(5 % family-wise per cell; {s.n_done} runs)",
            highlight=False,
        )
        return
    figures = ("value", "p", "n")
    table = _table(
        "strongest drivers per grid cell: random inputs associated with a metric beyond chance "
        "(Spearman rho, or circular-linear R for phases; p below the Bonferroni threshold of "
        "the cell)",
        ["grid", "metric", "follower", "input", "measure", *figures],
        figures,
    )
    for r in s.strongest.itertuples():
        _row(
            table, r.grid, r.metric, r.follower, r.input, r.measure,
            f"{r.value:+.2f}" if r.measure == "spearman" else f"{r.value:.2f}",
            f"{r.p_value:.1e}", r.n,
        )  # fmt: skip
    console.print(table)


def replay(
    store_path: Annotated[Path, typer.Argument(help="A sweep store written by `phalanx sweep`.")],
    run_id: Annotated[int, typer.Argument(help="The run index (0 .. runs - 1).", min=0)],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Output folder for result.nc and scenario.toml.")
    ] = Path("runs/replay"),
) -> None:
    """Re-simulate one run of a sweep with its full time series (result.nc, scenario.toml, as
    `phalanx run` writes them) and check that its metrics equal the stored ones bit for bit."""
    import phalanx as px

    px.enable_compilation_cache()
    rep = px.replay(store_path, run_id)
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "scenario.toml").write_text(rep.scenario_toml)
        path = px.save(rep.dataset, out / "result.nc")
    except OSError as exc:
        raise fail(f"output folder {str(out)!r} is not writable: {exc.strerror or exc}") from None
    console.print(
        f"run {run_id}: {len(rep.overrides)} override(s) on the base scenario; status "
        f"{rep.dataset.attrs['status']}; wrote {path}, {out / 'scenario.toml'}",
        highlight=False,
        markup=False,
    )
    if rep.identical:
        console.print(f"run {run_id}: metrics identical to the store, bit for bit", highlight=False)
    else:
        raise fail(
            f"run {run_id}: replay differs from the store in {', '.join(rep.mismatches)} "
            "(different phalanx version, dependencies or machine?)",
            1,
        )


def sweeps(
    show: Annotated[
        str | None, typer.Option(help="Print this bundled sweep's file (to copy and edit).")
    ] = None,
) -> None:
    """List the bundled sweeps with a one-line description each; `phalanx sweep NAME` runs
    one."""
    from ..sweep._spec import bundled_sweep_text, bundled_sweeps, unknown_sweep_message

    bundled = bundled_sweeps()
    if show is not None:
        if show not in bundled:
            raise fail(f"{show!r}: {unknown_sweep_message(show, list(bundled))}")
        sys.stdout.write(bundled_sweep_text(show))
        return
    table = Table(title="bundled sweeps", title_justify="left")
    table.add_column("name")
    table.add_column("description")
    for name, description in bundled.items():
        table.add_row(escape(name), escape(description))
    console.print(table)


def register(app: typer.Typer) -> None:
    """Add the `sweep`, `sweeps`, `summary` and `replay` commands to `app`."""
    commands: tuple[tuple[str, Callable[..., None]], ...] = (
        ("sweep", sweep),
        ("sweeps", sweeps),
        ("summary", summary),
        ("replay", replay),
    )
    for name, fn in commands:
        app.command(name)(reports_errors(fn))
