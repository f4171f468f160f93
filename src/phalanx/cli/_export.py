"""`phalanx export`: a result for the robotics viewers, Foxglove (MCAP) or rerun (RRD)
(io/_export.py, docs/export.md). Registered on the app by cli/_commands.py."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ._common import console, on_interrupt, reports_errors, writable_dir


def register(app: typer.Typer) -> None:
    """Add the `export` command to `app`."""
    app.command("export")(reports_errors(export))


def export(
    result: Annotated[Path, typer.Argument(help="A result.nc written by `phalanx run`.")],
    to: Annotated[
        str | None,
        typer.Option(
            "--to",
            help="mcap (Foxglove) or rrd (rerun). Default: what the suffix of --out says.",
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="The file to write. Default: beside the result, with its name and the suffix "
            ".mcap or .rrd (result.mcap).",
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Export a result for a robotics viewer: Foxglove (--to mcap) or rerun (--to rrd). The
    robots' poses as transforms from the frame "world", the formation links (red while
    attacked) and every recorded quantity of every robot as a time series. Needs the export
    extra: pip install "phalanx[export]"."""
    from ..io._check import check_file
    from ..io._export import SUFFIXES, export_format, export_result, require
    from ..io._folder import record

    fmt = export_format(to, out)
    require(fmt)  # a missing package is said before the result is read
    check_file(result)  # a file that is not a phalanx result is refused before it is read
    from ..io._results import read_checked

    ds = read_checked(result)
    out = out if out is not None else result.with_suffix(SUFFIXES[fmt])
    writable_dir(out.parent)
    on_interrupt(f"{out} is unchanged" if out.exists() else f"no {out.name} was written")
    written = export_result(ds, out, fmt, progress=not quiet)
    record(out.parent, [written.path], source=result)
    what = "messages" if fmt == "mcap" else "rows"
    console.print(
        f"wrote {written.path} ({written.messages} {what}, {written.samples} samples)",
        highlight=False,
    )
