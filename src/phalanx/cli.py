"""The `phalanx` command line: run, validate, scenarios, metrics, plot.

Bad input never gives a traceback: a one-line message naming the file, key or value and exit
code 2. A run that fails numerically still writes what it computed, says which robot,
quantity and time, and exits with code 1.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

app = typer.Typer(
    name="phalanx",
    help="Secure leader-follower formations of nonholonomic robots under deception attacks.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console(soft_wrap=True)
err_console = Console(stderr=True, soft_wrap=True)

EXIT_BAD_INPUT = 2
EXIT_NUMERICAL_FAILURE = 1


def _fail(message: str, code: int = EXIT_BAD_INPUT) -> typer.Exit:
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False)
    return typer.Exit(code)


def _writable_dir(path: Path) -> Path:
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".phalanx-write-test"):
            pass
    except OSError as exc:
        raise _fail(f"output folder {str(path)!r} is not writable: {exc.strerror or exc}") from None
    return path


def _load(scenario: str, overrides: list[str] | None):
    from .scenario import ScenarioError, load_scenario

    try:
        return load_scenario(scenario, overrides or [])
    except ScenarioError as exc:
        raise _fail(exc.render().replace("\n", "\n       ")) from None


def _metrics_table(ds, title: str) -> Table:
    from .metrics import formation_table

    m = formation_table(ds)
    table = Table(title=title, title_justify="left")
    for col in ("robot", "leader", "RMS |e1| [m]", "max |e1| [m]", "RMS |e2| [rad]",
                "max |e2| [rad]", "peak |tau| [N m]"):  # fmt: skip
        table.add_column(col, justify="right")
    for rid in m.robot.values:
        r = m.sel(robot=rid)
        table.add_row(
            str(int(rid)),
            str(int(ds.leader.sel(robot=rid))),
            f"{float(r.rms_e1):.4f}",
            f"{float(r.max_e1):.4f}",
            f"{float(r.rms_e2):.4f}",
            f"{float(r.max_e2):.4f}",
            f"{float(r.peak_tau):.1f}",
        )
    return table


@app.command()
def run(
    scenario: Annotated[
        str, typer.Argument(help="A scenario file (TOML) or a bundled name, e.g. paper-sine.")
    ],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Output folder (created if missing).")
    ] = Path("runs/latest"),
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="Override a scenario value, key=value with the file's key names, e.g. "
            "--set sim.t_final=20 --set controller.k1=10 --set 'formation.edges[0].l_d=2.5'. "
            "Repeatable.",
        ),
    ] = None,
    figures: Annotated[bool, typer.Option(help="Write the paper-style PNG figures.")] = True,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Simulate a scenario; write result.nc, scenario.toml and figures to the output folder,
    and print per-follower metrics (RMS and max |e1|, |e2| over t >= 10 s, peak |tau|)."""
    scn = _load(scenario, set_)
    out = _writable_dir(out)
    from . import _jax

    _jax.enable_compilation_cache()
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from .results import save, to_dataset
    from .scenario import build, scenario_to_toml
    from .sim.simulate import simulate

    try:
        built = build(scn)
    except ValueError as exc:
        raise _fail(f"{scenario}: {exc}") from None
    (out / "scenario.toml").write_text(scenario_to_toml(scn))
    progress = Progress(
        TextColumn("[bold]{task.description}"), BarColumn(),
        TextColumn("{task.percentage:>5.1f}% of {task.fields[t_final]:g} s"),
        TimeElapsedColumn(), console=err_console, disable=quiet,
    )  # fmt: skip
    with progress:
        task = progress.add_task(
            f"{scn.name} (compiling on first use)", total=1.0, t_final=built.t_final
        )

        def on_progress(fraction: float) -> None:
            progress.update(task, completed=fraction, description=scn.name)

        traj = simulate(
            built.loop, built.y0, built.t_final, built.sample_rate,
            built.settings, built.guards, on_progress=on_progress,
        )  # fmt: skip
    ds = to_dataset(built, traj)
    path = save(ds, out / "result.nc")
    written = [path, out / "scenario.toml"]
    if figures:
        from .plots import write_figures

        impulse = any(a.signal.kind == "pulses" for a in scn.attacks)
        written += write_figures(ds, out, impulse_panels=impulse)
    console.print(_metrics_table(ds, f"{scn.name}: per-follower metrics (t >= 10 s)"))
    console.print(f"solver: {built.settings.method}, {traj.num_steps} steps "
                  f"({traj.num_rejected} rejected)")  # fmt: skip
    console.print("wrote: " + ", ".join(str(p) for p in written), highlight=False)
    if traj.failure is not None:
        raise _fail(
            f"{scn.name}: run stopped — {traj.failure.message(built.robot_ids)}; the samples "
            f"up to then are in {path}",
            EXIT_NUMERICAL_FAILURE,
        )


@app.command()
def validate(
    files: Annotated[list[str], typer.Argument(help="Scenario files or bundled names.")],
    set_: Annotated[list[str] | None, typer.Option("--set", help="Overrides, key=value.")] = None,
) -> None:
    """Check scenario files without running them: prints 'ok' or every error."""
    from .scenario import ScenarioError, build, load_scenario

    failed = False
    for f in files:
        try:
            build(load_scenario(f, set_ or []))
        except ScenarioError as exc:
            err_console.print(exc.render(), highlight=False, markup=False)
            failed = True
        except ValueError as exc:
            err_console.print(f"{f}: {exc}", highlight=False, markup=False)
            failed = True
        else:
            console.print(f"{f}: ok", highlight=False)
    if failed:
        raise typer.Exit(EXIT_BAD_INPUT)


@app.command()
def scenarios(
    show: Annotated[
        str | None, typer.Option(help="Print this bundled scenario's file (to copy and edit).")
    ] = None,
) -> None:
    """List the bundled scenarios with a one-line description each."""
    from .scenario import bundled_description, bundled_names
    from .scenario.load import bundled_dir

    if show is not None:
        if show not in bundled_names():
            raise _fail(
                f"unknown bundled scenario {show!r} (bundled: {', '.join(bundled_names())})"
            )
        sys.stdout.write((bundled_dir() / f"{show}.toml").read_text())
        return
    table = Table(title="bundled scenarios", title_justify="left")
    table.add_column("name")
    table.add_column("description")
    for name in bundled_names():
        table.add_row(name, bundled_description(name))
    console.print(table)


def _open_result(path: Path):
    from .results import load

    if not path.is_file():
        raise _fail(f"{str(path)!r}: no such result file")
    try:
        return load(path)
    except (OSError, ValueError) as exc:
        raise _fail(f"{str(path)!r} is not a phalanx result (NetCDF): {exc}") from None


@app.command()
def metrics(result: Annotated[Path, typer.Argument(help="A result.nc written by `phalanx run`.")]):
    """Print the per-follower metrics of an existing result."""
    ds = _open_result(result)
    console.print(
        _metrics_table(ds, f"{ds.attrs.get('scenario_name', result)} ({ds.attrs.get('status')})")
    )


@app.command()
def plot(
    result: Annotated[Path, typer.Argument(help="A result.nc written by `phalanx run`.")],
    out: Annotated[
        Path | None, typer.Option(help="Folder for the PNGs (default: beside it).")
    ] = None,
) -> None:
    """Redraw the figures of an existing result (never re-simulates)."""
    from .plots import write_figures

    ds = _open_result(result)
    out = _writable_dir(out or result.parent)
    impulse = 'kind = "pulses"' in ds.attrs.get("scenario", "")
    for p in write_figures(ds, out, impulse_panels=impulse):
        console.print(f"wrote {p}", highlight=False)


def main() -> None:
    os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")
    app()


if __name__ == "__main__":
    main()
