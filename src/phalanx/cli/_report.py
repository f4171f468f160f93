"""`phalanx report`: the interactive HTML report of a run, a comparison or a sweep store
(phalanx/reports). Registered on the app by cli/_commands.py."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from ._common import console, reports_errors


def register(app: typer.Typer) -> None:
    """Add the `report` command to `app`."""
    app.command("report")(reports_errors(report))


def report(
    source: Annotated[
        Path,
        typer.Argument(
            help="A run's result.nc (or its folder), a `phalanx compare` folder, a sweep "
            "store (`phalanx sweep --out`) or a `phalanx attack` folder."
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="The HTML file to write. Default: report.html beside result.nc, in the "
            "compare folder, or in STORE/summary/.",
        ),
    ] = None,
    window: Annotated[
        str | None,
        typer.Option(
            "--window",
            help="Analysis window of a run's metrics table, 'T0:T1' in seconds (as for "
            "`phalanx metrics`).",
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing.")] = False,
) -> None:
    """Write a self-contained interactive HTML report (opens offline in any browser): the
    formation with a time slider and the time series of a run, the controllers of a
    comparison overlaid, or a sweep's cells, histograms and runs to click."""
    from ..reports import report as write_report

    start = time.perf_counter()
    path = write_report(source, out, window=window)
    if not quiet:
        size = path.stat().st_size / 1e6
        console.print(
            f"wrote: {path} ({size:.1f} MB, {time.perf_counter() - start:.1f} s)", highlight=False
        )
