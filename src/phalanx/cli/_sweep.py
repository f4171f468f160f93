"""CLI commands `sweep`, `summary`, `replay` (thin layers over phalanx.run_sweep,
summarize_sweep and replay); `register(app, command)` adds them to the typer app.

Bad input gives a one-line error and exit code 2, never a traceback; a sweep with failed runs
still exits 0 (the failures are data, stored with their messages); chunks that could not be
computed (a crashed task) give exit code 1 and are computed by `--resume`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ._common import console, err_console, fail, reports_errors


def sweep(
    sweep_file: Annotated[Path, typer.Argument(help="A sweep file (TOML), see docs/sweeps.md.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="The sweep store (a folder).")] = Path(
        "runs/sweep"
    ),
    resume: Annotated[
        bool, typer.Option("--resume", help="Continue an interrupted sweep in --out.")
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

    if not sweep_file.is_file():
        raise fail(f"{str(sweep_file)!r}: no such sweep file")
    plan = px.load_sweep(sweep_file)
    try:
        report = px.run_sweep(
            plan, out, resume=resume, scheduler=scheduler, workers=workers, progress=not quiet
        )
    except OSError as exc:
        if scheduler is not None:
            raise fail(f"cannot reach the dask scheduler {scheduler!r}: {exc}") from None
        raise fail(f"{str(out)!r}: {exc}") from None
    console.print(
        f"{plan.spec.name}: {report.done_before + report.computed}/{report.n_runs} runs in "
        f"{out} ({report.computed} now, {report.failed} of them failed; "
        f"{report.seconds:.1f} s)",
        highlight=False,
    )
    if report.task_errors:
        for e in report.task_errors:
            err_console.print(f"task error: {e}", highlight=False, markup=False)
        raise fail(
            f"{len(report.task_errors)} chunk(s) could not be computed; run again with --resume",
            1,
        )


def summary(
    store_path: Annotated[Path, typer.Argument(help="A sweep store written by `phalanx sweep`.")],
    figures: Annotated[
        Path | None,
        typer.Option("--figures", help="Folder for the histograms (default: STORE/summary)."),
    ] = None,
    per_follower: Annotated[
        bool, typer.Option("--per-follower", help="One row per follower instead of the mean.")
    ] = False,
    csv: Annotated[
        Path | None, typer.Option("--csv", help="Also write the table as CSV to this file.")
    ] = None,
) -> None:
    """Means with 95 % confidence intervals (Student t) of every stored metric per grid cell,
    failure rates, histograms of rms_e1 / rms_e2 per grid cell, and the random inputs that
    drive the metrics (Spearman rho, circular-linear R for phases; significant ones per cell
    after Bonferroni printed, every pair in FIGURES/drivers.csv)."""
    import phalanx as px

    s = px.summarize_sweep(
        store_path, per_follower=per_follower, out=figures or store_path / "summary"
    )
    title = (
        f"{s.name}: {s.n_done}/{s.n_runs} runs; mean and 95 % CI "
        f"(Student t) over ok runs{'' if per_follower else ' of the fleet-mean per run'}"
    )
    table = Table(title=title, title_justify="left")
    cols = ["grid", "follower", "metric", "n", "failed", "mean", "95 % CI"]
    for c in cols:
        # on a narrow terminal labels and numbers wrap (fold), never lose characters
        table.add_column(c, justify="left" if c in ("grid", "metric") else "right", overflow="fold")
    for r in s.table.itertuples():
        table.add_row(
            r.grid, str(r.follower), r.metric, str(r.n),
            f"{r.failed}/{r.runs} ({100 * r.failure_rate:.1f} %)",
            f"{r.mean:.5g}", f"[{r.ci95_low:.5g}, {r.ci95_high:.5g}]",
        )  # fmt: skip
    console.print(table)
    if len(s.failures):
        console.print(f"{len(s.failures)} failed run(s), e.g.:", highlight=False)
        for r in s.failures.head(5).itertuples():
            console.print(f"  run {int(r.run)}: {r.error}", highlight=False, markup=False)
    if csv is not None:
        s.table.to_csv(csv, index=False)
    if s.drivers.empty:
        console.print("drivers: no numeric input varies within a grid cell", highlight=False)
    elif s.strongest.empty:
        console.print(
            "drivers: no random input passes the Bonferroni threshold of any grid cell "
            f"(5 % family-wise per cell; {s.n_done} runs)",
            highlight=False,
        )
    else:
        table = Table(
            title="strongest drivers per grid cell: random inputs associated with a metric "
            "beyond chance (Spearman rho, or circular-linear R for phases; p below the "
            "Bonferroni threshold of the cell)",
            title_justify="left",
        )
        numbers = ("value", "p", "n")
        for c in ("grid", "metric", "follower", "input", "measure", *numbers):
            table.add_column(c, justify="right" if c in numbers else "left", overflow="fold")
        for r in s.strongest.itertuples():
            table.add_row(
                r.grid, r.metric, str(r.follower), r.input, r.measure,
                f"{r.value:+.2f}" if r.measure == "spearman" else f"{r.value:.2f}",
                f"{r.p_value:.1e}", str(r.n),
            )  # fmt: skip
        console.print(table)
    console.print("wrote: " + ", ".join(str(p) for p in s.written), highlight=False)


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
    )
    if rep.identical:
        console.print(f"run {run_id}: metrics identical to the store, bit for bit", highlight=False)
    else:
        raise fail(
            f"run {run_id}: replay differs from the store in {', '.join(rep.mismatches)} "
            "(different phalanx version, dependencies or machine?)",
            1,
        )


def register(app: typer.Typer) -> None:
    """Add the `sweep`, `summary` and `replay` commands to `app`."""
    for name, fn in (("sweep", sweep), ("summary", summary), ("replay", replay)):
        app.command(name)(reports_errors(fn))
