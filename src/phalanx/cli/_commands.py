"""The `phalanx` command line: run, validate, scenarios, metrics, plot, compare, animate (and
sweep, sweeps, summary, replay from cli/_sweep.py; report, attack, calibrate, detect and export from
their own modules). A thin layer over the public API: each
command reads its arguments, calls `phalanx`'s functions and prints what they return.

Bad input never gives a traceback: a one-line message naming the file, key or value and exit
code 2. A run that fails numerically still writes what it computed, says which robot,
quantity and time, and exits with code 1.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path
from typing import Annotated, Any, Literal, cast

from .._config import set_process_defaults

set_process_defaults()  # before anything imports equinox or starts XLA

import typer  # noqa: E402
from rich.table import Table  # noqa: E402

from ..io._interrupt import Interrupted, deferred, received  # noqa: E402
from ._common import (  # noqa: E402
    EXIT_BAD_INPUT,
    EXIT_NUMERICAL_FAILURE,
    console,
    err_console,
    fail,
    frame_records,
    internal_error,
    metric_warnings,
    on_interrupt,
    print_json,
    reports_errors,
    said,
    table_text,
    writable_dir,
)

app = typer.Typer(
    name="phalanx",
    help="Secure leader-follower formations of nonholonomic robots under deception attacks.",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    # plain help: units in brackets ([s], [m/s]) are text, not rich markup tags
    rich_markup_mode=None,
)


def _version(value: bool) -> None:
    if value:
        from .. import __version__

        console.print(f"phalanx {__version__}", highlight=False)
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """Secure leader-follower formations of nonholonomic robots under deception attacks."""


def command(*args, **kwargs):
    """`app.command`, with PhalanxErrors turned into one line and an exit code."""

    def register(fn):
        return app.command(*args, **kwargs)(reports_errors(fn))

    return register


SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="Override a scenario value, key=value with the file's key names, e.g. "
        "--set sim.t_final=20 --set controller.k1=10 --set 'formation.edges[0].l_d=2.5'. "
        "Repeatable.",
    ),
]


WindowOption = Annotated[
    str | None,
    typer.Option(
        "--window",
        help="Analysis window of the metrics, 'T0:T1' in seconds ('10:80', '10:', ':40'). "
        "Default: the paper's t >= 10 s where the run is long enough, otherwise its second "
        "half (the table title says which).",
    ),
]
JsonOption = Annotated[
    bool,
    typer.Option(
        "--json", help="Print the tables as JSON on stdout (messages and progress on stderr)."
    ),
]
FormatOption = Annotated[
    Literal["png", "pdf", "svg"], typer.Option("--format", help="Figure file format.")
]
DpiOption = Annotated[
    int | None,
    typer.Option("--dpi", min=20, max=2400, help="Figure resolution [dots/inch] (png)."),
]
StyleOption = Annotated[
    Literal["paper", "screen"],
    typer.Option(
        "--style",
        help="paper: single-column, serif, no title; screen: larger, with titles.",
    ),
]
TitlesOption = Annotated[
    bool | None,
    typer.Option(
        "--titles/--no-titles", help="Put 'Fig. N - scenario' above each figure (default: style's)."
    ),
]

RUN_FILES = ("result.nc", "scenario.toml")  # of a run folder, and of each run of a comparison
# the run table: (column of px.metrics, header, format)
RUN_COLUMNS = (
    ("leader", "leader", "{:d}"),
    ("rms_e1", "RMS |e1|\n[m]", "{:.4f}"),
    ("max_e1", "max |e1|\n[m]", "{:.4f}"),
    ("rms_e2", "RMS |e2|\n[rad]", "{:.4f}"),
    ("max_e2", "max |e2|\n[rad]", "{:.4f}"),
    ("peak_tau", "peak |tau|\n[N m]", "{:.1f}"),
)


def _safety_summary(ds) -> dict | None:
    """The run's safety in numbers (docs/safety.md), None without clearances."""
    if "clearance_robots" not in ds.data_vars:
        return None
    import math

    import phalanx as px

    df = px.safety_metrics(ds)
    effort = float(df.filter_effort.mean()) if df.filter_effort.notna().any() else None
    least = float(df.min_distance.min())
    return {
        "contacts": len(px.collisions(ds)),
        "min_distance": least if math.isfinite(least) else None,
        "time_unsafe": float(df.time_unsafe.sum()),
        "filter_effort": effort,
    }


def _figure_options(fmt: str, dpi: int | None, style: str, titles: bool | None):
    """The figure options of --format, --dpi, --style, --titles (bad values: PlotError, exit
    2); titles default to on for the screen style only."""
    import phalanx as px

    extra = {} if dpi is None else {"dpi": dpi}
    shown = titles if titles is not None else style == "screen"
    return px.plots.FigureOptions(
        format=cast(Any, fmt), style=cast(Any, style), titles=shown, **extra
    )


def _metrics(ds, window: str | None, shown: tuple[str, ...] | None = None):
    """px.metrics over the window; its warnings on stderr, only those about the `shown`
    columns if given."""
    import phalanx as px

    with metric_warnings(shown):
        return px.metrics(ds, window=window)


def _window_text(table) -> str:
    """What the analysis window of a px.metrics table is, for a table title."""
    return table.attrs["window"].description


def _metrics_table(table, title: str) -> Table:
    import math

    out = Table(title=table_text(title), title_justify="left")
    out.add_column("robot", justify="right")
    at_wheels = table.attrs.get("torque") == "tau_applied"  # under actuators: not the command
    for col, header, _ in RUN_COLUMNS:
        if col == "peak_tau" and at_wheels:
            header = "peak |tau|\nat wheels [N m]"
        out.add_column(table_text(header), justify="right")
    for rid, row in table.iterrows():
        cells = []
        for col, _, form in RUN_COLUMNS:
            value = row[col]
            if col == "leader":
                cells.append(form.format(int(value)))
            else:
                cells.append("-" if not math.isfinite(float(value)) else form.format(float(value)))
        out.add_row(str(int(rid)), *cells)
    return out


def _metrics_json(table) -> list[dict]:
    rows = table.reset_index()
    return frame_records(rows[["robot", *(c for c, _, _ in RUN_COLUMNS)]])


def _open_result(path: Path):
    """px.open_result, with the file's checks done before anything heavy is imported: a file
    that is not a phalanx result is refused at once."""
    from ..io._check import check_file

    check_file(path)
    from ..io._results import read_checked

    return read_checked(path)


def _stopped(ds) -> bool:
    """Whether a run ended early because it was interrupted (then nothing but what it computed
    is written); with no sample at all there is nothing to keep either."""
    from ..io._interrupt import stopped_by_signal

    if not stopped_by_signal(ds):
        return False
    if ds.sizes["time"] == 0:
        raise Interrupted(received() or signal.SIGINT)  # the note already says what is kept
    return True


def _impulse(scenario_toml: str) -> bool:
    """Whether a run has pulse attacks (then Fig. 8 is drawn too)."""
    return 'kind = "pulses"' in scenario_toml


@command()
def run(
    scenario: Annotated[
        str, typer.Argument(help="A scenario file (TOML) or a bundled name, e.g. paper-sine.")
    ],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Output folder (created if missing).")
    ] = Path("runs/latest"),
    set_: SetOption = None,
    figures: Annotated[bool, typer.Option(help="Write the paper's figures.")] = True,
    fmt: FormatOption = "png",
    dpi: DpiOption = None,
    style: StyleOption = "paper",
    titles: TitlesOption = None,
    window: WindowOption = None,
    lossless: Annotated[
        bool,
        typer.Option(
            "--lossless",
            help="Store every bit of every float in result.nc (default: rounded to 2^-28 "
            "relative, far below the solver tolerance; docs/results.md).",
        ),
    ] = False,
    json_: JsonOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Simulate a scenario; write result.nc, scenario.toml and figures to the output folder
    (which switches from an earlier run to this one as a unit when all are written), and print
    per-follower metrics (RMS and max |e1|, |e2| over the analysis window, peak |tau|)."""
    import phalanx as px

    from ..io._atomic import write_text
    from ..io._folder import OutputFolder, blocked
    from ..io._results import interrupted_result

    scn = px.load_scenario(scenario, set=set_ or [])
    options = _figure_options(fmt, dpi, style, titles) if figures else None
    out = writable_dir(out)
    problem = blocked(out, ("result.nc", "scenario.toml"))
    if problem is not None:
        raise fail(problem)
    with OutputFolder(out, "run") as unit:  # the folder switches to this run only when done
        on_interrupt(f"the run did not finish; {unit.unchanged()}")
        px.enable_compilation_cache()
        built = px.build(scn)
        write_text(unit.staging / "scenario.toml", built.scenario.to_toml())
        failure = None
        try:
            ds = px.simulate(built, progress=not quiet)
        except px.SimulationError as exc:
            ds, failure = exc.dataset, exc
        except KeyboardInterrupt as exc:  # the samples so far come with it (sim/_simulate.py)
            partial = interrupted_result(exc, built)
            if partial is None:
                raise  # not one chunk done: the folder stays as it was (the note says so)
            ds = partial
        stopped = _stopped(ds)
        figs, no_figures = [], stopped
        try:
            with deferred():  # a signal now waits for the result: then it is kept
                px.save(ds, unit.staging / "result.nc", significant_bits=52 if lossless else None)
            if options is not None and not stopped:
                figs = px.plots.write_figures(
                    ds, unit.staging, impulse_panels=_impulse(ds.attrs["scenario"]),
                    options=options,
                )  # fmt: skip
        except KeyboardInterrupt:  # the result is complete: keep it, without figures
            if options is not None:
                for p in unit.staging.glob(f"fig*.{options.format}"):
                    p.unlink()
            figs, no_figures = [], True
        status = "interrupted" if stopped else str(ds.attrs["status"])
        note = "figures not written (interrupted)" if no_figures else ""
        if stopped:
            note = "interrupted while simulating: the samples up to then, no figures"
        unit.commit(status=status, note=note)
    on_interrupt(f"the run in {out} is complete")
    path = out / "result.nc"
    written = [path, out / "scenario.toml", *(out / p.name for p in figs)]
    if stopped:
        raise Interrupted(
            received() or signal.SIGINT,
            f"the samples up to t = {float(ds.time[-1]):g} s are in {path} (status failed, "
            "interrupted); no figures",
        )
    if no_figures:
        raise Interrupted(
            received() or signal.SIGINT,
            f"the run is complete in {out}, without figures (`phalanx plot {path}` draws them)",
        )
    table = _metrics(ds, window, shown=tuple(c for c, _, _ in RUN_COLUMNS))
    safety = _safety_summary(ds)
    solver = {
        "method": ds.attrs["solver"],
        "steps": int(ds.attrs["num_steps"]),
        "rejected_steps": int(ds.attrs["num_rejected_steps"]),
    }
    if json_:
        print_json({
            "scenario": scn.name,
            "status": ds.attrs["status"],
            "failure": ds.attrs["failure"],
            "window": _window_text(table),
            "metrics": _metrics_json(table),
            "solver": solver,
            "hardware": ds.attrs["hardware"],
            "safety": safety,
            "written": [str(p) for p in written],
        })  # fmt: skip
    else:
        console.print(
            _metrics_table(table, f"{scn.name}: per-follower metrics, {_window_text(table)}")
        )
        steps = "plant steps" if solver["method"].startswith("sampled") else "steps"
        console.print(f"solver: {solver['method']}, {solver['steps']} {steps} "
                      f"({solver['rejected_steps']} rejected)")  # fmt: skip
        if solver["method"].startswith("sampled"):
            console.print(f"hardware: {ds.attrs['hardware']}", highlight=False)
        if safety is not None:
            effort = safety["filter_effort"]
            console.print(
                f"safety: {safety['contacts']} contacts, least clearance "
                f"{safety['min_distance']:.4g} m, {safety['time_unsafe']:.4g} s in contact"
                + ("" if effort is None else f", mean filter effort {effort:.4g} N m"),
                highlight=False,
            )
        console.print("wrote: " + ", ".join(str(p) for p in written), highlight=False)
    if failure is not None:
        raise fail(f"{failure}; the samples up to then are in {path}", EXIT_NUMERICAL_FAILURE)


@command()
def validate(
    files: Annotated[
        list[str],
        typer.Argument(help="Scenario or sweep files, or bundled scenario or sweep names."),
    ],
    set_: Annotated[list[str] | None, typer.Option("--set", help="Overrides, key=value.")] = None,
) -> None:
    """Check scenario or sweep files without running them: prints 'ok' or every error."""
    import phalanx as px

    from ..sweep._spec import is_sweep, validate_sweep_file

    failed = False
    for f in files:
        try:
            if is_sweep(f):
                validate_sweep_file(f, set=set_ or [])
            else:
                px.build(px.load_scenario(f, set=set_ or []))
        except px.ScenarioError as exc:
            err_console.print(exc.render(), highlight=False, markup=False)
            failed = True
        except px.SweepError as exc:
            err_console.print(str(exc), highlight=False, markup=False)
            failed = True
        else:
            console.print(f"{f}: ok", highlight=False)
    if failed:
        raise typer.Exit(EXIT_BAD_INPUT)


@command()
def scenarios(
    show: Annotated[
        str | None, typer.Option(help="Print this bundled scenario's file (to copy and edit).")
    ] = None,
) -> None:
    """List the bundled scenarios with a one-line description each."""
    import phalanx as px

    bundled = px.bundled_scenarios()
    if show is not None:
        from ..scenario._load import bundled_dir

        if show not in bundled:
            raise fail(f"unknown bundled scenario {show!r} (bundled: {', '.join(bundled)})")
        sys.stdout.write((bundled_dir() / f"{show}.toml").read_text())
        return
    table = Table(title="bundled scenarios", title_justify="left")
    table.add_column("name")
    table.add_column("description")
    for name, description in bundled.items():
        table.add_row(name, description)
    console.print(table)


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

    from ..analysis._report import column_label, fmt

    def width(texts) -> int:
        return max(len(t) for t in texts) + 3

    key_w = sum(width([k, *map(str, df[k])]) for k in keys)
    current: list[str]
    groups, current, used = [], [], key_w
    for c in columns:
        w = width([column_label(c), *(fmt(v) for v in df[c])])
        if current and used + w > max(console.width, 40):
            groups.append(current)
            current, used = [], key_w
        current.append(c)
        used += w
    groups.append(current)
    tables = []
    for n, group in enumerate(groups):
        # borderless (box.SIMPLE): set apart from the main run table, whose rows start with a bar
        heading = table_text(title) if n == 0 else None
        table = Table(title=heading, title_justify="left", box=box.SIMPLE)
        for k in keys:
            table.add_column(k, justify="right", no_wrap=True)
        for c in group:
            table.add_column(table_text(column_label(c)), justify="right", no_wrap=True)
        for _, row in df.iterrows():
            table.add_row(*[str(row[k]) for k in keys], *[fmt(row[c]) for c in group])
        tables.append(table)
    return tables


def _robot_id(label: object) -> object:
    """A robot's id as the JSON "metrics" rows give it (an int); a formation row's label
    ("mean", "max") as it is."""
    text = str(label)
    return int(text) if text.lstrip("-").isdigit() else text


@command()
def metrics(
    result: Annotated[Path, typer.Argument(help="A result.nc written by `phalanx run`.")],
    window: WindowOption = None,
    json_: JsonOption = False,
):
    """Print the per-follower metrics of an existing result: the run table, then IAE/ITAE,
    settling times, ultimate bounds, effort, chattering and attack-bound estimates (formulas:
    docs/results.md, Metrics), with formation rows (mean, max over followers)."""
    ds = _open_result(result)
    import phalanx as px

    from ..analysis._report import metrics_frame

    with metric_warnings():
        table = px.metrics(ds, window=window)
        df = metrics_frame({"result": ds}, window=window)  # its warnings are the same ones
    name = ds.attrs.get("scenario_name", str(result))
    if json_:
        print_json({
            "scenario": name,
            "status": ds.attrs.get("status"),
            "window": _window_text(table),
            "metrics": _metrics_json(table),
            "extended": [
                {**row, "robot": _robot_id(row["robot"])}
                for row in frame_records(df[["robot", *EXTENDED_COLUMNS]])
            ],
        })  # fmt: skip
        return
    console.print(
        _metrics_table(table, f"{name} ({ds.attrs.get('status')}), {_window_text(table)}")
    )
    console.print(
        *_frame_tables(
            df[["robot", *EXTENDED_COLUMNS]],
            EXTENDED_COLUMNS,
            f"more metrics (tracking, chattering over {_window_text(table)}; settling to "
            "|e| <= 0.05; ultimate bound: last quarter of the run)",
        )
    )


@command()
def plot(
    result: Annotated[Path, typer.Argument(help="A result.nc written by `phalanx run`.")],
    out: Annotated[
        Path | None, typer.Option(help="Folder for the figures (default: beside it).")
    ] = None,
    fmt: FormatOption = "png",
    dpi: DpiOption = None,
    style: StyleOption = "paper",
    titles: TitlesOption = None,
) -> None:
    """Redraw the figures of an existing result (never re-simulates)."""
    import phalanx as px

    from ..io._folder import record

    ds = _open_result(result)
    options = _figure_options(fmt, dpi, style, titles)
    out = writable_dir(out or result.parent)
    on_interrupt(f"the figures written so far are in {out}, each complete")
    impulse = _impulse(ds.attrs.get("scenario", ""))
    paths = px.plots.write_figures(ds, out, impulse_panels=impulse, options=options)
    record(out, paths, source=result)  # into the run folder: part of that run from now on
    for p in paths:
        console.print(f"wrote {p}", highlight=False)


@command()
def compare(
    scenario: Annotated[str, typer.Argument(help="A scenario file or a bundled name.")],
    controllers: Annotated[
        str,
        typer.Option(
            help="Comma-separated controller kinds: secure, secure-hardened, dsc-rbfn, "
            "kinematic, exact-model, sliding-mode, or a kind of your own "
            "(phalanx.register_controller, an installed plug-in)."
        ),
    ] = "secure,dsc-rbfn,kinematic,exact-model,sliding-mode",
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")] = Path("runs/compare"),
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", help="Scenario overrides applied to every run, key=value."),
    ] = None,
    figures: Annotated[bool, typer.Option(help="Write the overlay figures.")] = True,
    fmt: FormatOption = "png",
    dpi: DpiOption = None,
    style: StyleOption = "paper",
    titles: TitlesOption = None,
    window: WindowOption = None,
    json_: JsonOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars.")] = False,
) -> None:
    """Run one scenario once per controller (same seed, same attacks: every follower switched
    to that kind), print a metrics table, write DIR/<kind>/result.nc, metrics.csv, overlay
    figures and report.md."""
    import phalanx as px

    from ..sweep._compare import controller_plan

    kinds = [k.strip() for k in controllers.split(",") if k.strip()]
    known = px.controller_kinds()
    unknown = [k for k in kinds if k not in known]
    if not kinds or unknown:
        raise fail(
            f"--controllers: unknown kind(s) {', '.join(map(repr, unknown)) or '(none given)'}; "
            f"known: {', '.join(known)}"
        )
    if len(set(kinds)) != len(kinds):
        raise fail("--controllers: a kind is listed twice")
    options = _figure_options(fmt, dpi, style, titles) if figures else None
    base = px.load_scenario(scenario, set=set_ or [])
    from ..io._folder import blocked

    controller_plan(base, kinds)  # validate every run before writing or simulating any
    out = writable_dir(out)
    names = ["metrics.csv", "report.md", *(f"{k}/{n}" for k in kinds for n in RUN_FILES)]
    problem = blocked(out, names)
    if problem is not None:
        raise fail(problem)
    on_interrupt(f"the comparison did not finish; {out} is unchanged")
    px.enable_compilation_cache()
    with metric_warnings(COMPACT_COLUMNS):
        result = px.compare(
            base,
            kinds,
            out=out,
            figures=figures,
            figure_options=options,
            window=window,
            progress=not quiet,
        )
    form = result.frame[result.frame.robot == "mean"]
    title = f"{base.name}: formation metrics (mean over followers; {result.window.description})"
    written = [result.report, result.csv, *result.figures]
    failed = [k for k, ds in result.results.items() if ds.attrs.get("status") != "ok"]
    if json_:
        print_json({
            "scenario": base.name,
            "window": result.window.description,
            "formation": frame_records(form),
            "followers": frame_records(result.frame[result.frame.robot != "mean"]),
            "failed": {k: result.results[k].attrs.get("failure") for k in failed},
            "written": [str(p) for p in written],
        })  # fmt: skip
    else:
        console.print(*_frame_tables(form, COMPACT_COLUMNS, title, keys=("controller",)))
        console.print("wrote: " + ", ".join(str(p) for p in written), highlight=False)
    if failed:
        raise fail(
            "run stopped for "
            + "; ".join(f"{k}: {result.results[k].attrs.get('failure')}" for k in failed),
            EXIT_NUMERICAL_FAILURE,
        )


@command()
def animate(
    result: Annotated[Path, typer.Argument(help="A result.nc written by `phalanx run`.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="formation.gif or .mp4")] = Path(
        "formation.gif"
    ),
    fps: Annotated[int, typer.Option(min=1, max=120, help="Frames per second [1/s].")] = 20,
    every: Annotated[
        int, typer.Option(min=1, help="Use every K-th sample of the result as a frame.")
    ] = 10,
    trail: Annotated[float, typer.Option(min=0.0, help="Trail length [s].")] = 10.0,
    dpi: Annotated[int, typer.Option(min=20, max=600, help="Frame resolution [dots/inch].")] = 80,
    labels: Annotated[bool, typer.Option(help="Label each robot with its id.")] = True,
    renderer: Annotated[
        str,
        typer.Option(
            help="matplotlib (the plane from above) or mujoco (the robots as MuJoCo bodies, "
            "offscreen: needs the mujoco extra and EGL or OSMesa)."
        ),
    ] = "matplotlib",
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Animate a result: robots as oriented triangles labelled with their ids, sensor points,
    leader-follower links (red dashed while that link is attacked), trails, in a frame that
    holds every robot throughout; or, with --renderer mujoco, the robots as MuJoCo bodies.
    GIF via Pillow; MP4 needs ffmpeg."""
    import phalanx as px

    from ..io._folder import record

    ds = _open_result(result)
    writable_dir(out.parent)
    on_interrupt(f"{out} is unchanged" if out.exists() else "no animation was written")
    written = px.animate(
        ds,
        out,
        fps=fps,
        every=every,
        trail=trail,
        dpi=dpi,
        labels=labels,
        progress=not quiet,
        renderer=renderer,
    )
    record(out.parent, [written.path], source=result)
    console.print(f"wrote {written.path} ({written.frames} frames)", highlight=False)


def _register_sweep_commands() -> None:
    from ._sweep import register

    register(app)


_register_sweep_commands()


def _register_report_command() -> None:
    from ._report import register

    register(app)


_register_report_command()


def _register_attack_command() -> None:
    from ._attack import register

    register(app)


_register_attack_command()


def _register_detect_commands() -> None:
    from ._detect import register

    register(app)


_register_detect_commands()


def _register_export_command() -> None:
    from ._export import register

    register(app)


_register_export_command()


def main() -> None:
    """The console script: the app, and the last guard for what escapes typer itself (each
    command has its own, cli/_common.py: reports_errors). The process then ends without
    Python's finalization (`exit_process`: its files are closed and its streams flushed by
    then; tearing JAX and every module down one object at a time took about a second)."""
    from .._config import exit_process

    code: int | str | None = 0
    try:
        app()
    except SystemExit as exc:
        if exc.code == 128 + signal.SIGINT and not said.error:  # typer's silent exit 130
            fail("interrupted by Ctrl-C (SIGINT) before the command started; nothing was done")
        code = exc.code
    except Exception as exc:
        code = internal_error(exc)
    exit_process(code)


if __name__ == "__main__":
    main()


def _register_fleet_commands() -> None:
    from ._fleet import register

    register(app)


_register_fleet_commands()
