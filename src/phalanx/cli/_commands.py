"""The `phalanx` command line: run, validate, scenarios, metrics, plot, compare, animate (and
sweep, summary, replay from cli/_sweep.py). A thin layer over the public API: each command
reads its arguments, calls `phalanx`'s functions and prints what they return.

Bad input never gives a traceback: a one-line message naming the file, key or value and exit
code 2. A run that fails numerically still writes what it computed, says which robot,
quantity and time, and exits with code 1.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

from .._config import set_process_defaults

set_process_defaults()  # before anything imports equinox or starts XLA

import typer  # noqa: E402
from rich.table import Table  # noqa: E402

from ._common import (  # noqa: E402
    EXIT_BAD_INPUT,
    EXIT_NUMERICAL_FAILURE,
    console,
    err_console,
    fail,
    reports_errors,
    writable_dir,
)

app = typer.Typer(
    name="phalanx",
    help="Secure leader-follower formations of nonholonomic robots under deception attacks.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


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


def _metrics_table(ds, title: str) -> Table:
    import phalanx as px

    m = px.metrics(ds)
    table = Table(title=title, title_justify="left")
    for col in ("robot", "leader", "RMS |e1| [m]", "max |e1| [m]", "RMS |e2| [rad]",
                "max |e2| [rad]", "peak |tau| [N m]"):  # fmt: skip
        table.add_column(col, justify="right")
    for rid, r in m.iterrows():
        table.add_row(
            str(int(rid)),
            str(int(r.leader)),
            f"{float(r.rms_e1):.4f}",
            f"{float(r.max_e1):.4f}",
            f"{float(r.rms_e2):.4f}",
            f"{float(r.max_e2):.4f}",
            f"{float(r.peak_tau):.1f}",
        )
    return table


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
    figures: Annotated[bool, typer.Option(help="Write the paper-style PNG figures.")] = True,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Simulate a scenario; write result.nc, scenario.toml and figures to the output folder,
    and print per-follower metrics (RMS and max |e1|, |e2| over t >= 10 s, peak |tau|)."""
    import phalanx as px

    scn = px.load_scenario(scenario, set=set_ or [])
    out = writable_dir(out)
    px.enable_compilation_cache()
    built = px.build(scn)
    (out / "scenario.toml").write_text(built.scenario.to_toml())
    failure = None
    try:
        ds = px.simulate(built, progress=not quiet)
    except px.SimulationError as exc:
        ds, failure = exc.dataset, exc
    path = px.save(ds, out / "result.nc")
    written = [path, out / "scenario.toml"]
    if figures:
        written += px.plots.write_figures(ds, out, impulse_panels=_impulse(ds.attrs["scenario"]))
    console.print(_metrics_table(ds, f"{scn.name}: per-follower metrics (t >= 10 s)"))
    console.print(f"solver: {built.settings.method}, {ds.attrs['num_steps']} steps "
                  f"({ds.attrs['num_rejected_steps']} rejected)")  # fmt: skip
    console.print("wrote: " + ", ".join(str(p) for p in written), highlight=False)
    if failure is not None:
        raise fail(f"{failure}; the samples up to then are in {path}", EXIT_NUMERICAL_FAILURE)


@command()
def validate(
    files: Annotated[list[str], typer.Argument(help="Scenario files or bundled names.")],
    set_: Annotated[list[str] | None, typer.Option("--set", help="Overrides, key=value.")] = None,
) -> None:
    """Check scenario files without running them: prints 'ok' or every error."""
    import phalanx as px

    failed = False
    for f in files:
        try:
            px.build(px.load_scenario(f, set=set_ or []))
        except px.ScenarioError as exc:
            err_console.print(exc.render(), highlight=False, markup=False)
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
        table = Table(title=title if n == 0 else None, title_justify="left", box=box.SIMPLE)
        for k in keys:
            table.add_column(k, justify="right", no_wrap=True)
        for c in group:
            table.add_column(column_label(c), justify="right", no_wrap=True)
        for _, row in df.iterrows():
            table.add_row(*[str(row[k]) for k in keys], *[fmt(row[c]) for c in group])
        tables.append(table)
    return tables


@command()
def metrics(result: Annotated[Path, typer.Argument(help="A result.nc written by `phalanx run`.")]):
    """Print the per-follower metrics of an existing result: the run table, then IAE/ITAE,
    settling times, ultimate bounds, effort, chattering and attack-bound estimates (formulas:
    docs/results.md, Metrics), with formation rows (mean, max over followers)."""
    import phalanx as px

    from ..analysis._report import metrics_frame

    ds = px.open_result(result)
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


@command()
def plot(
    result: Annotated[Path, typer.Argument(help="A result.nc written by `phalanx run`.")],
    out: Annotated[
        Path | None, typer.Option(help="Folder for the PNGs (default: beside it).")
    ] = None,
) -> None:
    """Redraw the figures of an existing result (never re-simulates)."""
    import phalanx as px

    ds = px.open_result(result)
    out = writable_dir(out or result.parent)
    impulse = _impulse(ds.attrs.get("scenario", ""))
    for p in px.plots.write_figures(ds, out, impulse_panels=impulse):
        console.print(f"wrote {p}", highlight=False)


@command()
def compare(
    scenario: Annotated[str, typer.Argument(help="A scenario file or a bundled name.")],
    controllers: Annotated[
        str,
        typer.Option(
            help="Comma-separated controller kinds: secure, dsc-rbfn, kinematic, exact-model, "
            "sliding-mode, or a kind of your own (phalanx.register_controller, an installed "
            "plug-in)."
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
    base = px.load_scenario(scenario, set=set_ or [])
    controller_plan(base, kinds)  # validate every run before writing or simulating any
    out = writable_dir(out)
    px.enable_compilation_cache()
    result = px.compare(base, kinds, out=out, figures=figures, progress=not quiet)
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
    fps: Annotated[int, typer.Option(min=1, max=120, help="Frames per second.")] = 20,
    every: Annotated[
        int, typer.Option(min=1, help="Use every K-th sample of the result as a frame.")
    ] = 10,
    trail: Annotated[float, typer.Option(min=0.0, help="Trail length [s].")] = 10.0,
) -> None:
    """Animate a result: robots as oriented triangles, sensor points, leader-follower links
    (red dashed while that link is attacked), trails. GIF via Pillow; MP4 needs ffmpeg."""
    import phalanx as px

    written = px.animate(px.open_result(result), out, fps=fps, every=every, trail=trail)
    console.print(f"wrote {written.path} ({written.frames} frames)", highlight=False)


def _register_sweep_commands() -> None:
    from ._sweep import register

    register(app)


_register_sweep_commands()


def main() -> None:
    app()


if __name__ == "__main__":
    main()
