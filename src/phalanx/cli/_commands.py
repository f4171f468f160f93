"""The `phalanx` command line: run, validate, scenarios, metrics, plot, compare, animate.

Bad input never gives a traceback: a one-line message naming the file, key or value and exit
code 2. A run that fails numerically still writes what it computed, says which robot,
quantity and time, and exits with code 1.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path
from typing import Annotated

from .._config import set_process_defaults

set_process_defaults()  # before anything imports equinox or starts XLA

import typer  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.markup import escape  # noqa: E402
from rich.table import Table  # noqa: E402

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
    from ..scenario._load import ScenarioError, load_scenario

    try:
        return load_scenario(scenario, overrides or [])
    except ScenarioError as exc:
        raise _fail(exc.render().replace("\n", "\n       ")) from None


def _metrics_table(ds, title: str) -> Table:
    from ..analysis._metrics import formation_table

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
    from .. import _config

    _config.enable_compilation_cache()
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from ..io._results import save, to_dataset
    from ..scenario._build import build
    from ..scenario._load import scenario_to_toml
    from ..sim._simulate import simulate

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
        from ..io._figures import write_figures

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
    from ..scenario._build import build
    from ..scenario._load import ScenarioError, load_scenario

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
    from ..scenario._load import bundled_description, bundled_dir, bundled_names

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
    from ..io._results import load

    if not path.is_file():
        raise _fail(f"{str(path)!r}: no such result file")
    try:
        return load(path)
    except (OSError, ValueError) as exc:
        raise _fail(f"{str(path)!r} is not a phalanx result (NetCDF): {exc}") from None


EXTENDED_COLUMNS = ("iae_e1", "itae_e1", "iae_e2", "itae_e2", "settle_e1", "settle_e2",
                    "ub_e1", "ub_e2", "effort", "tv_tau", "hf_tau", "f_tau", "hf_omega",
                    "a_hat_v_max", "a_hat_v_ratio", "a_hat_w_max", "a_hat_w_ratio")  # fmt: skip


COMPACT_COLUMNS = ("rms_e1", "rms_e2", "ub_e1", "ub_e2", "settle_e1", "peak_tau", "tv_tau",
                   "hf_tau", "a_hat_v_ratio")  # fmt: skip


def _frame_tables(df, columns, title: str, keys=("robot",)) -> list[Table]:
    """The metrics of `df` as tables whose columns are never truncated: the columns are
    packed greedily into as many tables as the console width needs (one title, repeated key
    columns)."""
    from rich import box

    from ..sweep._compare import _fmt, column_label

    def width(texts) -> int:
        return max(len(t) for t in texts) + 3

    key_w = sum(width([k, *map(str, df[k])]) for k in keys)
    groups, current, used = [], [], key_w
    for c in columns:
        w = width([column_label(c), *(_fmt(v) for v in df[c])])
        if current and used + w > max(console.width, 40):
            groups.append(current)
            current, used = [], key_w
        current.append(c)
        used += w
    groups.append(current)
    tables = []
    for n, group in enumerate(groups):
        # borderless (box.SIMPLE): set apart from the main run table, whose rows start with a bar
        table = Table(title=title if n == 0 else None, title_justify="left", box=box.SIMPLE)
        for k in keys:
            table.add_column(k, justify="right", no_wrap=True)
        for c in group:
            table.add_column(column_label(c), justify="right", no_wrap=True)
        for _, row in df.iterrows():
            table.add_row(*[str(row[k]) for k in keys], *[_fmt(row[c]) for c in group])
        tables.append(table)
    return tables


@app.command()
def metrics(result: Annotated[Path, typer.Argument(help="A result.nc written by `phalanx run`.")]):
    """Print the per-follower metrics of an existing result: the run table, then IAE/ITAE,
    settling times, ultimate bounds, effort, chattering and attack-bound estimates (formulas:
    docs/results.md, Metrics), with formation rows (mean, max over followers)."""
    from ..sweep._compare import metrics_frame

    ds = _open_result(result)
    console.print(
        _metrics_table(ds, f"{ds.attrs.get('scenario_name', result)} ({ds.attrs.get('status')})")
    )
    df = metrics_frame({"result": ds})
    console.print(
        *_frame_tables(
            df[["robot", *EXTENDED_COLUMNS]],
            EXTENDED_COLUMNS,
            "more metrics (tracking, chattering over t >= 10 s; settling to |e| <= 0.05; "
            "ultimate bound: last quarter of the run)",
        )
    )


@app.command()
def plot(
    result: Annotated[Path, typer.Argument(help="A result.nc written by `phalanx run`.")],
    out: Annotated[
        Path | None, typer.Option(help="Folder for the PNGs (default: beside it).")
    ] = None,
) -> None:
    """Redraw the figures of an existing result (never re-simulates)."""
    from ..io._figures import write_figures

    ds = _open_result(result)
    out = _writable_dir(out or result.parent)
    impulse = 'kind = "pulses"' in ds.attrs.get("scenario", "")
    for p in write_figures(ds, out, impulse_panels=impulse):
        console.print(f"wrote {p}", highlight=False)


@app.command()
def compare(
    scenario: Annotated[str, typer.Argument(help="A scenario file or a bundled name.")],
    controllers: Annotated[
        str,
        typer.Option(
            help="Comma-separated controller kinds: secure, dsc-rbfn, kinematic, exact-model, "
            "sliding-mode."
        ),
    ] = "secure,dsc-rbfn,kinematic,exact-model,sliding-mode",
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")] = Path("runs/compare"),
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", help="Scenario overrides applied to every run, key=value."),
    ] = None,
    figures: Annotated[bool, typer.Option(help="Write the overlay figures.")] = True,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars.")] = False,
) -> None:
    """Run one scenario once per controller (same seed, same attacks: every follower switched
    to that kind), print a metrics table, write DIR/<kind>/result.nc, metrics.csv, overlay
    figures and report.md."""
    from .._registry import controllers as controller_registry

    kinds = [k.strip() for k in controllers.split(",") if k.strip()]
    unknown = [k for k in kinds if k not in controller_registry.names()]
    if not kinds or unknown:
        raise _fail(
            f"--controllers: unknown kind(s) {', '.join(map(repr, unknown)) or '(none given)'}; "
            f"known: {', '.join(controller_registry.names())}"
        )
    if len(set(kinds)) != len(kinds):
        raise _fail("--controllers: a kind is listed twice")
    base = _load(scenario, set_)
    from ..sweep._compare import controller_overrides

    for k in kinds:  # validate every run before simulating any
        _load(scenario, [*(set_ or []), *controller_overrides(base, k)])
    out = _writable_dir(out)
    from .. import _config

    _config.enable_compilation_cache()
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from ..sweep._compare import compare as run_compare

    progress = Progress(
        TextColumn("[bold]{task.description}"), BarColumn(),
        TextColumn("{task.percentage:>5.1f}%"), TimeElapsedColumn(),
        console=err_console, disable=quiet,
    )  # fmt: skip
    tasks = {}
    with progress:
        for k in kinds:
            tasks[k] = progress.add_task(f"{k} (waiting)", total=1.0, start=False)

        def on_start(kind: str) -> None:
            progress.start_task(tasks[kind])
            progress.update(tasks[kind], description=f"{kind} (compiling on first use)")

        def on_progress(kind: str, fraction: float) -> None:
            progress.update(tasks[kind], completed=fraction, description=kind)

        try:
            result = run_compare(
                scenario, kinds, out, set_ or [], on_start=on_start, on_progress=on_progress,
                figures=figures,
            )  # fmt: skip
        except ValueError as exc:
            raise _fail(f"{scenario}: {exc}") from None
    form = result.frame[result.frame.robot == "mean"]
    console.print(
        *_frame_tables(
            form,
            COMPACT_COLUMNS,
            f"{base.name}: formation metrics (mean over followers)",
            keys=("controller",),
        )
    )
    failed = [k for k, ds in result.results.items() if ds.attrs.get("status") != "ok"]
    written = [result.report, result.csv, *result.figures]
    console.print("wrote: " + ", ".join(str(p) for p in written), highlight=False)
    if failed:
        raise _fail(
            "run stopped for "
            + "; ".join(f"{k}: {result.results[k].attrs.get('failure')}" for k in failed),
            EXIT_NUMERICAL_FAILURE,
        )


@app.command()
def animate(
    result: Annotated[Path, typer.Argument(help="A result.nc written by `phalanx run`.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="formation.gif or .mp4")] = Path(
        "formation.gif"
    ),
    fps: Annotated[int, typer.Option(min=1, max=120, help="Frames per second.")] = 20,
    every: Annotated[
        int, typer.Option(min=1, help="Use every K-th sample of the result as a frame.")
    ] = 10,
    trail: Annotated[float, typer.Option(min=0.0, help="Trail length [s].")] = 10.0,
) -> None:
    """Animate a result: robots as oriented triangles, sensor points, leader-follower links
    (red dashed while that link is attacked), trails. GIF via Pillow; MP4 needs ffmpeg."""
    from ..io._animate import AnimationError, write_animation

    ds = _open_result(result)
    try:
        path, n = write_animation(ds, out, fps=fps, every=every, trail=trail)
    except AnimationError as exc:
        raise _fail(str(exc)) from None
    console.print(f"wrote {path} ({n} frames)", highlight=False)


def _register_sweep_commands() -> None:
    from ._sweep import register

    register(app)


_register_sweep_commands()


def main() -> None:
    app()


if __name__ == "__main__":
    main()
