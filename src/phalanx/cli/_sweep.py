"""CLI commands `sweep`, `summary`, `replay`; `register(app)` adds them to a typer app.

Bad input gives a one-line error and exit code 2, never a traceback; a sweep with failed runs
still exits 0 (the failures are data, stored with their messages); chunks that could not be
computed (a crashed task) give exit code 1 and are computed by `--resume`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

console = Console(soft_wrap=True)
err_console = Console(stderr=True, soft_wrap=True)
EXIT_BAD_INPUT = 2


def _fail(message: str, code: int = EXIT_BAD_INPUT) -> typer.Exit:
    err_console.print(f"[bold red]error:[/] {escape(' '.join(message.split()))}", highlight=False)
    return typer.Exit(code)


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
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from ..sweep._runner import SweepRefused, run_sweep
    from ..sweep._spec import SweepError, load_sweep

    if not sweep_file.is_file():
        raise _fail(f"{str(sweep_file)!r}: no such sweep file")
    try:
        plan = load_sweep(sweep_file)
    except SweepError as exc:
        lines = str(exc).splitlines()
        more = f" (and {len(lines) - 1} more problem(s))" if len(lines) > 1 else ""
        raise _fail(lines[0] + more) from None
    progress = Progress(
        TextColumn("[bold]{task.description}"), BarColumn(),
        TextColumn("{task.completed}/{task.total} runs"),
        TextColumn("failed {task.fields[failed]}"),
        TextColumn("{task.fields[rate]} runs/s"),
        TimeElapsedColumn(), TimeRemainingColumn(),
        console=err_console, disable=quiet,
    )  # fmt: skip
    state = {"task": None, "failed": 0, "t0": 0.0, "new": 0}

    def on_start(total: int, done: int) -> None:
        import time

        state["t0"] = time.perf_counter()
        state["task"] = progress.add_task(
            plan.spec.name, total=total, completed=done, failed=0, rate="-"
        )

    def on_chunk(res) -> None:
        import time

        n = res.data.sizes["run"]
        state["new"] += n
        state["failed"] += int((res.data.status.values != "ok").sum())
        rate = state["new"] / max(time.perf_counter() - state["t0"], 1e-9)
        progress.update(state["task"], advance=n, failed=state["failed"], rate=f"{rate:.2f}")

    try:
        with progress:
            report = run_sweep(
                plan, out, resume=resume, scheduler=scheduler, workers=workers,
                on_start=on_start, on_chunk=on_chunk,
            )  # fmt: skip
    except SweepRefused as exc:
        raise _fail(str(exc)) from None
    except OSError as exc:
        if scheduler is not None:
            raise _fail(f"cannot reach the dask scheduler {scheduler!r}: {exc}") from None
        raise _fail(f"{str(out)!r}: {exc}") from None
    console.print(
        f"{plan.spec.name}: {report.done_before + report.computed}/{report.n_runs} runs in "
        f"{out} ({report.computed} now, {report.failed} of them failed; "
        f"{report.seconds:.1f} s)",
        highlight=False,
    )
    if report.task_errors:
        for e in report.task_errors:
            err_console.print(f"task error: {e}", highlight=False, markup=False)
        raise _fail(
            f"{len(report.task_errors)} chunk(s) could not be computed; run again with --resume",
            1,
        )


def _open_store(path: Path):
    from ..sweep import _store as store

    try:
        attrs = store.read_attrs(path)
        return attrs, store.open_runs(path)
    except store.StoreError as exc:
        raise _fail(str(exc)) from None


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
    from ..sweep._summary import drivers, histograms, strongest_drivers, summarize

    attrs, runs = _open_store(store_path)
    df = summarize(runs, attrs, per_follower=per_follower)
    n_done = runs.sizes["run"]
    title = (
        f"{attrs.get('name')}: {n_done}/{attrs.get('n_runs')} runs; mean and 95 % CI "
        f"(Student t) over ok runs{'' if per_follower else ' of the fleet-mean per run'}"
    )
    table = Table(title=title, title_justify="left")
    cols = ["grid", "follower", "metric", "n", "failed", "mean", "95 % CI"]
    for c in cols:
        # on a narrow terminal labels and numbers wrap (fold), never lose characters
        table.add_column(c, justify="left" if c in ("grid", "metric") else "right", overflow="fold")
    for r in df.itertuples():
        table.add_row(
            r.grid, str(r.follower), r.metric, str(r.n),
            f"{r.failed}/{r.runs} ({100 * r.failure_rate:.1f} %)",
            f"{r.mean:.5g}", f"[{r.ci95_low:.5g}, {r.ci95_high:.5g}]",
        )  # fmt: skip
    console.print(table)
    failed = runs.status.values != "ok"
    if failed.any():
        console.print(f"{int(failed.sum())} failed run(s), e.g.:", highlight=False)
        for run in runs.run.values[failed][:5]:
            msg = str(runs.error.sel(run=run).values)
            console.print(f"  run {int(run)}: {msg}", highlight=False, markup=False)
    if csv is not None:
        df.to_csv(csv, index=False)
    folder = figures or store_path / "summary"
    written = histograms(runs, attrs, folder)
    influence = drivers(runs, attrs)
    strong = strongest_drivers(influence)
    if influence.empty:
        console.print("drivers: no numeric input varies within a grid cell", highlight=False)
    elif strong.empty:
        console.print(
            "drivers: no random input passes the Bonferroni threshold of any grid cell "
            f"(5 % family-wise per cell; {runs.sizes['run']} runs)",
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
        for r in strong.itertuples():
            table.add_row(
                r.grid, r.metric, str(r.follower), r.input, r.measure,
                f"{r.value:+.2f}" if r.measure == "spearman" else f"{r.value:.2f}",
                f"{r.p_value:.1e}", str(r.n),
            )  # fmt: skip
        console.print(table)
    folder.mkdir(parents=True, exist_ok=True)
    influence.to_csv(folder / "drivers.csv", index=False)  # always: never leave a stale file
    written.append(folder / "drivers.csv")
    console.print("wrote: " + ", ".join(str(p) for p in written), highlight=False)


def replay(
    store_path: Annotated[Path, typer.Argument(help="A sweep store written by `phalanx sweep`.")],
    run_id: Annotated[int, typer.Argument(help="The run index (0 .. runs - 1).", min=0)],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Output folder for result.nc and scenario.toml.")
    ] = Path("runs/replay"),
) -> None:
    """Re-simulate one run of a sweep with its full time series (result.nc, scenario.toml, as
    `phalanx run` writes them) and check that its metrics equal the stored ones bit for bit."""
    import phalanx

    from ..sweep import _store as store
    from ..sweep._replay import replay as do_replay

    phalanx.enable_compilation_cache()
    from ..io._results import save

    try:
        rep = do_replay(store_path, run_id)
    except store.StoreError as exc:
        raise _fail(str(exc)) from None
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "scenario.toml").write_text(rep.scenario_toml)
        path = save(rep.dataset, out / "result.nc")
    except OSError as exc:
        raise _fail(f"output folder {str(out)!r} is not writable: {exc.strerror or exc}") from None
    console.print(
        f"run {run_id}: {len(rep.overrides)} override(s) on the base scenario; status "
        f"{rep.dataset.attrs['status']}; wrote {path}, {out / 'scenario.toml'}",
        highlight=False,
    )
    if rep.identical:
        console.print(f"run {run_id}: metrics identical to the store, bit for bit", highlight=False)
    else:
        raise _fail(
            f"run {run_id}: replay differs from the store in {', '.join(rep.mismatches)} "
            "(different phalanx version, dependencies or machine?)",
            1,
        )


def register(app: typer.Typer) -> None:
    """Add the `sweep`, `summary` and `replay` commands to `app`."""
    app.command("sweep")(sweep)
    app.command("summary")(summary)
    app.command("replay")(replay)
