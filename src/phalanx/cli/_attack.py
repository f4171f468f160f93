"""`phalanx attack`: synthesise the worst-case deception attack of a scenario (phalanx/attack),
compare it with the best sinusoid, random search and the scenario's own attack, per
controller. Registered on the app by cli/_commands.py."""

from __future__ import annotations

import math
import shlex
import sys
from pathlib import Path
from typing import Annotated

import typer

from ._common import console, fail, on_interrupt, reports_errors, writable_dir


def register(app: typer.Typer) -> None:
    app.command("attack")(reports_errors(attack))


def _span(text: str | None, what: str) -> tuple[float, float] | None:
    if text is None:
        return None
    a, sep, b = text.partition(":")
    try:
        if not sep:
            raise ValueError
        return float(a), float(b)
    except ValueError:
        raise fail(f"{what}: {text!r} is not 'T0:T1' in seconds (e.g. '0:80')") from None


def _band(text: str) -> tuple[float, float]:
    lo, sep, hi = text.partition(":")
    try:
        band = (float(lo), float(hi))
    except ValueError:
        band = (math.nan, math.nan)
    if not sep or not (0.0 < band[0] <= band[1] < math.inf):
        raise fail(f"--sine-band: {text!r} is not 'LO:HI' with 0 < LO <= HI in Hz (e.g. '0.02:20')")
    return band


def attack(
    scenario: Annotated[str, typer.Argument(help="A scenario file (TOML) or a bundled name.")],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Output folder (created if missing).")
    ] = Path("runs/attack"),
    objective: Annotated[
        str,
        typer.Option(
            help="rms_e1, rms_e2, ise_e1, ise_e2, max_e1, max_e2 (smooth max), "
            "exit_time (when |e1| first leaves --band-e1, in [s]; minimised) or min_distance "
            "(a crash: the least clearance to a robot or an obstacle, in [m]; minimised)."
        ),
    ] = "rms_e1",
    budget: Annotated[
        str,
        typer.Option(
            help="Amplitude bound per attacked field, e.g. 'v=1.0,omega=1.0' (a bare "
            "'v' is bounded by --energy only)."
        ),
    ] = "v=1.0,omega=1.0",
    energy: Annotated[
        float | None,
        typer.Option(help="Energy budget: the sum over channels of int a^2 dt over the window."),
    ] = None,
    band: Annotated[
        float | None, typer.Option(help="Band limit [Hz] (uses the Fourier basis).")
    ] = None,
    links: Annotated[
        str | None,
        typer.Option(
            help="The attacker's links, e.g. '0,2->4' (a transmitter: all its links). "
            "Default: the scenario's attacked links."
        ),
    ] = None,
    window: Annotated[
        str | None, typer.Option(help="When the attacker acts, 'T0:T1' [s]. Default: the run.")
    ] = None,
    objective_window: Annotated[
        str | None,
        typer.Option(help="The objective's window 'T0:T1' [s]. Default: t >= 10 s (the paper's)."),
    ] = None,
    follower: Annotated[
        int | None, typer.Option(help="One follower's robot id (default: the whole fleet).")
    ] = None,
    basis: Annotated[
        str | None, typer.Option(help="spline (default) or fourier (default with --band).")
    ] = None,
    knot_spacing: Annotated[float, typer.Option(help="Spline knot spacing [s].")] = 0.05,
    band_e1: Annotated[float, typer.Option(help="exit_time: the band on |e1| [m].")] = 0.05,
    iterations: Annotated[int, typer.Option(help="Adam iterations per restart.")] = 30,
    restarts: Annotated[int, typer.Option(help="Seeded restarts.")] = 3,
    learning_rate: Annotated[float, typer.Option("--lr", help="Adam's step in z.")] = 0.15,
    seed: Annotated[int, typer.Option(help="Seed of the restarts and random search.")] = 0,
    controllers: Annotated[
        str | None,
        typer.Option(
            help="Comma-separated controller kinds, each attacked by its own worst "
            "case (default: the scenario's own), e.g. "
            "'secure,dsc-rbfn,sliding-mode,kinematic'."
        ),
    ] = None,
    sine_frequencies: Annotated[
        int, typer.Option(help="Frequencies of the sinusoid grid (log-spaced over --sine-band).")
    ] = 12,
    sine_band: Annotated[
        str, typer.Option(help="The sinusoid grid's frequencies 'LO:HI' [Hz].")
    ] = "0.02:5",
    sine_phases: Annotated[int, typer.Option(help="Phases of the sinusoid grid.")] = 4,
    warm_start: Annotated[
        bool,
        typer.Option(
            help="Start the first restart from the best sinusoid of the grid (spline "
            "basis); the others start at random."
        ),
    ] = True,
    horizon: Annotated[
        float | None,
        typer.Option(
            help="Truncated backpropagation [s]: no gradient crosses a span this long (for a "
            "chaotic loop, docs/attacks.md). Default: the exact gradient."
        ),
    ] = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Continue from OUT/KIND/checkpoint.nc.")
    ] = False,
    stealthy: Annotated[
        str | None,
        typer.Option(
            help="The worst attack this on-board detector kind does not see (chi2, "
            "windowed-chi2, cusum): its statistic stays below the threshold at every sample, "
            "checked by replay (docs/detection.md). The scenario's own [detector] of that "
            "kind, or --calibration / --threshold."
        ),
    ] = None,
    calibration: Annotated[
        Path | None,
        typer.Option(help="--stealthy: the calibration file (phalanx calibrate) to evade."),
    ] = None,
    threshold: Annotated[
        float | None, typer.Option(help="--stealthy: the detector's threshold, as a number.")
    ] = None,
    set_: Annotated[
        list[str] | None, typer.Option("--set", help="Override a scenario value (repeatable).")
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars.")] = False,
) -> None:
    """Find the attack that hurts most: gradient ascent of the objective through the
    differentiable closed loop, within the budget; write attack.toml (a scenario that `phalanx
    run` replays), attack.nc (the history), report.md and figures, and compare the found attack
    with the best sinusoid, random search and the scenario's own attack."""
    import phalanx as px

    from ..attack._report import report_markdown, write_controller_files
    from ..attack._study import comparison_table, copy_first, study
    from ..attack._synthesize import OptimiserOptions, setup_problem
    from ..io._atomic import write_text

    scn = px.load_scenario(scenario, set=set_ or [])
    evade = _stealthy(stealthy, calibration, threshold)
    kinds = [k.strip() for k in controllers.split(",")] if controllers else [scn.controller.kind]
    known = px.controller_kinds()
    for k in kinds:
        if k not in known:
            raise fail(f"--controllers: unknown kind {k!r} (known: {', '.join(known)})")
    chosen_basis = basis or ("fourier" if band is not None else "spline")
    options = OptimiserOptions(iterations, restarts, learning_rate, seed=seed)
    objective_options = {"band": band_e1} if objective == "exit_time" else None
    attack_window = _span(window, "--window")
    grid_band = _band(sine_band)
    score_window = _span(objective_window, "--objective-window")
    setup = lambda kind: setup_problem(  # noqa: E731
        scn,
        objective=objective,
        budget=budget,
        energy=energy,
        band=band,
        links=links,
        follower=follower,
        controller=kind,
        basis=chosen_basis,
        knot_spacing=knot_spacing,
        objective_options=objective_options,
        window=attack_window,
        objective_window=score_window,
        horizon=horizon,
        stealthy=evade,
    )
    setup(kinds[0])  # a bad reach, budget or objective fails before anything runs
    out = writable_dir(out)
    on_interrupt(
        f"every finished iteration is in {out}/KIND/checkpoint.nc: the same command with "
        "--resume continues from there"
    )
    px.enable_compilation_cache()
    studies = study(
        setup,
        kinds,
        options,
        out=out,
        resume=resume,
        sine_frequencies=sine_frequencies,
        sine_phases=sine_phases,
        sine_band=grid_band,
        progress=not quiet,
        warm_start=warm_start,
    )
    written = []
    for st in studies:
        written += write_controller_files(out, st)
    copy_first(out, kinds[0])
    command = "phalanx attack " + " ".join(shlex.quote(a) for a in sys.argv[2:])
    turn = _leader_turn(scn)
    written.append(
        write_text(out / "report.md", report_markdown(studies, command, turn, warm_start))
    )
    table = comparison_table(studies)
    from rich.table import Table

    t = Table(title=f"{scn.name}: {studies[0].synthesis.objective.describe()}")
    for col in ("controller", "attack", "objective", "found / this"):
        t.add_column(col)
    for row in table.to_dict("records"):
        v = row["objective"]
        shown = "broke" if v is None or v != v else f"{v:.5g}"
        ratio = row["found / this"]
        t.add_row(
            row["controller"], row["attack"], shown, "-" if ratio != ratio else f"{ratio:.3g}"
        )
    console.print(t)
    console.print(
        f"wrote: {out / 'attack.toml'}, {out / 'attack.nc'}, {out / 'report.md'} "
        f"and per controller {', '.join(kinds)}/",
        highlight=False,
    )


def _stealthy(kind: str | None, calibration: Path | None, threshold: float | None):
    """The `stealthy` argument of the synthesis from --stealthy, --calibration, --threshold."""
    if kind is None:
        if calibration is not None or threshold is not None:
            raise fail("--calibration and --threshold go with --stealthy KIND")
        return None
    if calibration is not None and threshold is not None:
        raise fail("--stealthy: give --calibration or --threshold, not both")
    if calibration is not None:
        return {"kind": kind, "calibration": str(calibration.expanduser().resolve())}
    if threshold is not None:
        return {"kind": kind, "threshold": threshold}
    return kind


def _leader_turn(scn) -> tuple[float, float] | None:
    """The window of the leader's angular-velocity command, if it has one finite one."""
    spans = [(s.start, s.end) for s in scn.leader.omega]
    finite = [(a, b) for a, b in spans if a == a and b == b and abs(a) < 1e12 and abs(b) < 1e12]
    return finite[0] if len(finite) == 1 else None
