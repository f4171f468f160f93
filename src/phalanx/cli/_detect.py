"""`phalanx calibrate` and `phalanx detect`: a detector's threshold for a false-alarm rate, and
how well detectors see attacks (phalanx/detection, docs/detection.md). Registered on the app
by cli/_commands.py."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import typer

from ._common import console, fail, reports_errors, writable_dir

SetOption = Annotated[
    list[str] | None, typer.Option("--set", help="Override a scenario value (repeatable).")
]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars.")]


def register(app: typer.Typer) -> None:
    app.command("calibrate")(reports_errors(calibrate))
    app.command("detect")(reports_errors(detect))


def _options(pairs: list[str] | None, what: str) -> dict[str, Any]:
    """`key=value` pairs as a dict, values parsed as TOML (numbers, booleans, strings)."""
    import tomllib

    out: dict[str, Any] = {}
    for pair in pairs or []:
        key, sep, text = pair.partition("=")
        if not sep or not key.strip():
            raise fail(f"{what}: {pair!r} is not key=value (e.g. drift=3)")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        out[key.strip()] = value
    return out


def _command(name: str, scenario: str, *pairs: tuple[str, object]) -> str:
    """The command line that makes the same output (for the files' provenance)."""
    import shlex

    words = ["phalanx", name, scenario]
    for flag, value in pairs:
        for v in value if isinstance(value, list) else [value]:
            if v is not None:
                words += [flag, str(v)]
    return " ".join(shlex.quote(w) for w in words)


def _scenario(scenario: str, set_: list[str] | None):
    import phalanx as px

    return px.load_scenario(scenario, set=set_ or [])


def calibrate(
    scenario: Annotated[str, typer.Argument(help="A scenario file (TOML) or a bundled name.")],
    detector: Annotated[
        str, typer.Option(help="The detector kind: chi2, windowed-chi2, cusum or a plug-in's.")
    ] = "cusum",
    false_alarms: Annotated[
        str, typer.Option(help="The false-alarm rate to calibrate to: 1/h, 10/h, 2/min, 0.5.")
    ] = "1/h",
    runs: Annotated[int, typer.Option(help="Attack-free runs (seeds first-seed, ...).")] = 100,
    first_seed: Annotated[int, typer.Option(help="The seed of the first run.")] = 1,
    option: Annotated[
        list[str] | None,
        typer.Option(
            "--option",
            help="A detector or residual key, key=value (repeatable): window=20, drift=3, "
            "process_noise=0.02.",
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="The calibration file. Default: calibration-KIND.toml."),
    ] = None,
    set_: SetOption = None,
    quiet: QuietOption = False,
) -> None:
    """Calibrate a detector's threshold to a false-alarm rate (alarms per hour of follower
    operation) on the scenario's attack-free runs with sensor noise, and write the
    calibration file a scenario's [detector] table names (calibration = "FILE")."""
    import phalanx as px

    scn = _scenario(scenario, set_)
    path = out or Path(f"calibration-{detector}.toml")
    writable_dir(path.parent if str(path.parent) else Path("."))
    cal = px.calibrate_detector(
        scn,
        detector,
        false_alarms,
        runs=runs,
        first_seed=first_seed,
        options=_options(option, "--option"),
        progress=not quiet,
    )
    made = _command("calibrate", scenario, ("--detector", detector),
                    ("--false-alarms", false_alarms), ("--runs", runs),
                    ("--first-seed", first_seed), ("--option", option or []),
                    ("--set", set_ or []))  # fmt: skip
    written = cal.write(path, command=made)
    lo, hi = cal.interval
    console.print(
        f"{cal.detector}: threshold {cal.threshold:.6g} gives {cal.alarms} alarms in "
        f"{cal.hours:.4g} follower-hours ({cal.rate:.3g}/h, 95 % interval {lo:.3g} to "
        f"{hi:.3g}; target {cal.false_alarms_per_hour:g}/h)",
        highlight=False,
    )
    console.print(f"wrote {written}", highlight=False)


def _detector_options(pairs: list[str] | None, kinds: list[str]) -> dict[str, dict[str, Any]]:
    """`--option cusum.drift=3`: per detector kind."""
    out: dict[str, dict[str, Any]] = {k: {} for k in kinds}
    for key, value in _options(pairs, "--option").items():
        kind, dot, name = key.partition(".")
        if not dot or kind not in out:
            raise fail(
                f"--option {key}={value}: write KIND.KEY=VALUE with KIND one of "
                f"{', '.join(kinds)} (e.g. cusum.drift=3)"
            )
        out[kind][name] = value
    return out


def detect(
    scenario: Annotated[str, typer.Argument(help="A scenario file (TOML) or a bundled name.")],
    detectors: Annotated[
        str, typer.Option(help="Comma-separated detector kinds.")
    ] = "chi2,windowed-chi2,cusum",
    false_alarms: Annotated[
        str, typer.Option(help="The false-alarm rate each detector is calibrated to.")
    ] = "1/h",
    attacks: Annotated[
        str,
        typer.Option(
            help="Comma-separated attack kinds: bias, ramp, sine-0.1, sine-1, sine-2.3, "
            "sine-5, pulses, replay, or file:PATH (the [[attacks]] of a scenario file, e.g. "
            "the attack.toml of `phalanx attack`)."
        ),
    ] = "bias,ramp,sine-0.1,sine-1,sine-2.3,sine-5,pulses,replay",
    amplitude: Annotated[
        float, typer.Option(help="The false data's amplitude on v [m/s] and omega [rad/s].")
    ] = 0.1,
    onset: Annotated[
        float | None, typer.Option(help="When the attacks start [s]. Default: t_final / 4.")
    ] = None,
    window: Annotated[
        float, typer.Option(help="A detection counts within this long after the onset [s].")
    ] = 10.0,
    runs: Annotated[int, typer.Option(help="Attack-free calibration runs.")] = 100,
    attack_runs: Annotated[int, typer.Option(help="Runs per attack kind.")] = 20,
    option: Annotated[
        list[str] | None,
        typer.Option("--option", help="A detector's key, KIND.KEY=VALUE (repeatable)."),
    ] = None,
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Output folder (created if missing).")
    ] = Path("runs/detect"),
    set_: SetOption = None,
    quiet: QuietOption = False,
) -> None:
    """Calibrate each detector to the false-alarm rate, then measure its detection
    probability, delay and false alarms per attack kind over a Monte Carlo with sensor noise,
    and its ROC and AUC; write detection.nc, detection.csv, roc.png and a calibration file
    per detector."""
    import phalanx as px

    from ..detection._evaluate import write_study

    scn = _scenario(scenario, set_)
    kinds = [k.strip() for k in detectors.split(",") if k.strip()]
    known = px.detector_kinds()
    for k in kinds:
        if k not in known:
            raise fail(f"--detectors: unknown kind {k!r} (known: {', '.join(known)})")
    out = writable_dir(out)
    study = px.evaluate_detectors(
        scn,
        kinds,
        false_alarms=false_alarms,
        attacks=[a.strip() for a in attacks.split(",") if a.strip()],
        amplitude=amplitude,
        onset=onset,
        window=window,
        runs=runs,
        attack_runs=attack_runs,
        options=_detector_options(option, kinds),
        progress=not quiet,
    )
    made = _command("detect", scenario, ("--detectors", detectors),
                    ("--false-alarms", false_alarms), ("--attacks", attacks),
                    ("--amplitude", amplitude), ("--onset", onset), ("--window", window),
                    ("--runs", runs), ("--attack-runs", attack_runs),
                    ("--option", option or []), ("--set", set_ or []))  # fmt: skip
    written = write_study(study, out, command=made)
    from rich.table import Table

    ds = study.dataset
    t = Table(
        title=f"{scn.name}: detectors at {ds.attrs['false_alarms_per_hour']:g} false alarms/h"
    )
    for col in ("detector", "attack", "P(detect)", "delay [s]", "false alarms/h", "AUC"):
        t.add_column(col)
    for row in study.table().to_dict("records"):
        t.add_row(
            row["detector"],
            row["attack"],
            f"{row['probability']:.2f}",
            "-" if math.isnan(row["delay_median"]) else f"{row['delay_median']:.3g}",
            "-" if math.isnan(row["false_alarms_before"]) else f"{row['false_alarms_before']:.3g}",
            f"{row['auc']:.3f}",
        )
    console.print(t)
    console.print(f"wrote: {', '.join(str(p) for p in written)}", highlight=False)
