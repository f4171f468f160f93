"""Robots as they are built (docs/findings.md, section 6): how slowly each controller may sample
paper-sine and still hold the formation, and what a small robot's sensors, motors and network
cost it at 100 Hz.

    python examples/hardware_study.py --out runs/hardware                  # both studies
    python examples/hardware_study.py --out runs/hardware --study rate --controllers secure
    python examples/hardware_study.py --out runs/hardware --study effects --torque-limit 50

Rate study: per controller, the continuous run, then sim.control_rate on a descending grid of
rates, then a bisection (geometric, in the rate) between the last rate that holds and the first
that does not. A rate holds when the run ends without a guard stop and its fleet RMS e1 over
t >= 10 s (the mean over the followers of phalanx.metrics' rms_e1, as in findings.md sections
1-2) is within `--tolerance` (1.2x) of the continuous run's. T* = 1 / (the slowest rate that
holds with every faster rate tried holding too); the table also gives the slowest grid rate that
holds at all and the fastest that stops on a guard.

Effects study: at 100 Hz, the ideal loop and each effect of a built robot alone, then all of
them together ([sensors] preset "small-robot", a torque limit, a motor lag, network delay,
Bernoulli loss), all but one, and the parts that interact; fleet metrics per row, the effects
drawn from sim.seed (noise, loss) over `--seeds` seeds. Then the torque limit and the motor lag
alone over a range of values.

Writes OUT/rates.csv and OUT/thresholds.csv, OUT/effects.csv (one row per run and follower),
OUT/limits.csv (a scan of the torque limit alone), OUT/torque_demand.csv and
OUT/hardware_study.md (the tables printed); OUT/cache.jsonl keeps every run's metrics, so a
second call with the same arguments recomputes nothing (delete it after an engine change). Only
phalanx's public API is used.
"""

from __future__ import annotations

import argparse
import json
import math
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np
import pandas as pd

import phalanx as px

SCENARIO = "paper-sine"
OWN_KIND = "secure"  # paper-sine's own controller: its own gains (as `phalanx compare`)
RATES = (2000.0, 1000.0, 500.0, 200.0, 100.0, 50.0, 20.0, 10.0, 5.0, 2.0)  # [Hz]
CONTROLLERS = ("secure", "secure-hardened", "dsc-rbfn", "sliding-mode", "kinematic", "exact-model")
MODES = ("exact-filter", "euler")
# Each compiled program keeps ~700 memory mappings until JAX's caches are cleared, and Linux
# allows 65,530 per process (vm.max_map_count): ~90 programs, then XLA cannot allocate memory
CLEAR_EVERY = 40


@dataclass(frozen=True)
class Outcome:
    """One run: its per-follower metrics (over the samples computed) and how it ended."""

    label: str
    frame: pd.DataFrame
    failure: str  # "" when the run completed
    seconds: float
    dataset: object = None  # the result, when asked for

    @property
    def ok(self) -> bool:
        return not self.failure

    def fleet(self, column: str, how: str = "mean") -> float:
        if column not in self.frame:  # a run that stopped before the window
            return math.nan
        values = self.frame[column]
        return float(values.max() if how == "max" else values.mean())


def controller_override(kind: str) -> list[str]:
    """The run of `kind`: the scenario's own table for its own kind, the kind's defaults else."""
    return [] if kind == OWN_KIND else [f'controller={{kind="{kind}"}}']


class Runner:
    """Simulates paper-sine with overrides; a guard stop is an outcome, not an error. Every
    outcome is appended to `cache` (JSON lines, keyed by the overrides), so that a study cut
    short (a crash, Ctrl-C) continues where it stopped; delete the file to recompute."""

    def __init__(self, cache: Path):
        self.cache = cache
        self.known = {}
        self.simulated = 0
        if cache.exists():
            for line in cache.read_text().splitlines():
                entry = json.loads(line)
                self.known[entry["key"]] = entry

    def __call__(self, label: str, overrides: list[str], keep: bool = False) -> Outcome:
        """`keep`: the Outcome holds the result Dataset (always simulated then)."""
        key = json.dumps(overrides)
        if key in self.known and not keep:
            e = self.known[key]
            frame = pd.DataFrame(**e["frame"]).rename_axis("robot")
            return Outcome(label, frame, e["failure"], e["seconds"])
        out = simulate(label, overrides, keep)
        self.simulated += 1
        if self.simulated % CLEAR_EVERY == 0:
            jax.clear_caches()
        entry = {
            "key": key,
            "frame": out.frame.to_dict(orient="split"),
            "failure": out.failure,
            "seconds": out.seconds,
        }
        with self.cache.open("a") as f:
            f.write(json.dumps(entry) + "\n")
        self.known[key] = entry
        return out


def simulate(label: str, overrides: list[str], keep: bool) -> Outcome:
    scenario = px.load_scenario(SCENARIO, overrides)
    start = time.perf_counter()
    failure = ""
    try:
        ds = px.simulate(scenario)
    except px.SimulationError as exc:
        ds = exc.dataset
        failure = f"stopped at {exc.time:.1f} s (robot {exc.robot}: {exc.quantity})"
    seconds = time.perf_counter() - start
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", px.MetricWarning)
        frame = px.metrics(ds) if float(ds.time[-1]) >= 20.0 else empty_metrics(ds)
    return Outcome(label, frame, failure, seconds, ds if keep else None)


def empty_metrics(ds) -> pd.DataFrame:
    """NaN metrics for a run that stopped before the window held any sample worth measuring."""
    ids = [int(r) for r in ds.robot.values if int(ds.leader.sel(robot=r)) >= 0]
    columns = ["rms_e1", "rms_e2", "max_e1", "max_e2", "effort", "peak_tau"]
    return pd.DataFrame(np.nan, index=pd.Index(ids, name="robot"), columns=columns)


def numbers(text: str) -> list[float]:
    return [float(v) for v in text.split(",")]


def sampled(rate: float, mode: str) -> list[str]:
    return [f"sim.control_rate={rate:g}", f'sim.controller_update="{mode}"']


# ----------------------------------------------------------------------------- rate study
def holds(outcome: Outcome, reference: float, tolerance: float) -> bool:
    return outcome.ok and outcome.fleet("rms_e1") <= tolerance * reference


def bisect_rates(good: float, bad: float, steps: int, probe) -> tuple[float, float]:
    """Narrow (good, bad) rates by `steps` geometric bisections; `probe(rate)` says if it holds.
    Rates are rounded to 3 significant digits (a compiled program per rate)."""
    for _ in range(steps):
        mid = float(f"{math.sqrt(good * bad):.3g}")
        if mid in (good, bad):
            break
        if probe(mid):
            good = mid
        else:
            bad = mid
    return good, bad


def rate_study(run: Runner, kinds, modes, rates, steps: int, tolerance: float):
    """(rows of every run, one summary row per controller and mode)."""
    runs, summary = [], []
    for kind in kinds:
        base = controller_override(kind)
        cont = run(f"{kind} continuous", base)
        runs.append(row(cont, kind, "continuous", math.inf))
        for mode in modes:
            found = search(run, kind, mode, cont.fleet("rms_e1"), rates, steps, tolerance, runs)
            summary.append(found)
    return pd.DataFrame(runs), pd.DataFrame(summary)


def search(run: Runner, kind, mode, reference, rates, steps, tolerance, runs: list) -> dict:
    """The grid, then the bisection, of one controller and update mode (rows added to `runs`)."""
    stops = []

    def probe(rate: float) -> bool:
        out = run(f"{kind} {mode} {rate:g} Hz", controller_override(kind) + sampled(rate, mode))
        runs.append(row(out, kind, mode, rate, reference))
        print(f"  {out.label}: {describe(out)} ({out.seconds:.1f} s)", flush=True)
        if not out.ok:
            stops.append(rate)
        return holds(out, reference, tolerance)

    verdicts = [probe(rate) for rate in rates]
    found = threshold(rates, verdicts, steps, probe)
    return {
        "controller": kind,
        "mode": mode,
        "continuous_rms_e1": reference,
        **found,
        "fastest_stop_hz": max(stops, default=None),
    }


def threshold(rates, verdicts, steps: int, probe) -> dict:
    """T* from the grid verdicts (descending rates) and the bisection after the first miss, and
    the slowest grid rate that holds at all (below a miss, when the verdicts are not monotone)."""
    first_bad = next((i for i, v in enumerate(verdicts) if not v), None)
    if first_bad is None:
        good, bad = rates[-1], None
    elif first_bad == 0:
        good, bad = None, rates[0]
    else:
        good, bad = bisect_rates(rates[first_bad - 1], rates[first_bad], steps, probe)
    holding = [r for r, v in zip(rates, verdicts, strict=True) if v]
    return {
        "slowest_good_hz": good,
        "fastest_bad_hz": bad,
        "T_star_ms": 1000.0 / good if good else math.nan,
        "slowest_holding_hz": min(holding, default=None),
    }


def row(outcome: Outcome, kind: str, mode: str, rate: float, reference=math.nan) -> dict:
    per = {f"rms_e1_f{r}": v for r, v in outcome.frame["rms_e1"].items()}
    return {
        "controller": kind,
        "mode": mode,
        "rate_hz": rate,
        "fleet_rms_e1": outcome.fleet("rms_e1"),
        "ratio": outcome.fleet("rms_e1") / reference if reference == reference else 1.0,
        "fleet_rms_e2": outcome.fleet("rms_e2"),
        **per,
        "failure": outcome.failure,
        "seconds": outcome.seconds,
    }


def describe(outcome: Outcome) -> str:
    rms = f"RMS e1 {outcome.fleet('rms_e1'):.4f} m"
    return f"{rms}, {outcome.failure}" if outcome.failure else rms


def rate_table(runs: pd.DataFrame, tolerance: float) -> str:
    """Markdown: fleet RMS e1 (ratio to continuous) per rate, one column per controller/mode."""
    sampled_runs = runs[runs["mode"] != "continuous"]
    columns = list(dict.fromkeys(zip(sampled_runs.controller, sampled_runs["mode"], strict=True)))
    head = "| rate [Hz] | T [ms] | " + " | ".join(f"{k} ({m})" for k, m in columns) + " |"
    lines = [head, "|" + "---|" * (len(columns) + 2)]
    cont = runs[runs["mode"] == "continuous"].set_index("controller").fleet_rms_e1
    lines.append("| continuous | 0 | " + " | ".join(f"{cont[k]:.4f}" for k, _ in columns) + " |")
    for rate in sorted(sampled_runs.rate_hz.unique(), reverse=True):
        cells = []
        for kind, mode in columns:
            hit = sampled_runs[
                (sampled_runs.controller == kind)
                & (sampled_runs["mode"] == mode)
                & (sampled_runs.rate_hz == rate)
            ]
            cells.append(rate_cell(hit.iloc[0], tolerance) if len(hit) else "")
        lines.append(f"| {rate:g} | {1000 / rate:.3g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def rate_cell(r, tolerance: float) -> str:
    if r.failure:
        return f"fails ({r.failure.split(' (')[0].replace('stopped at ', '')})"
    mark = "" if r.ratio <= tolerance else " ✗"
    return f"{r.fleet_rms_e1:.4f} ({r.ratio:.2f}x){mark}"


def threshold_table(summary: pd.DataFrame) -> str:
    lines = [
        "| controller | update | continuous RMS e1 [m] | slowest rate that holds [Hz] | "
        "fastest that misses [Hz] | T* [ms] | slowest grid rate that holds at all [Hz] | "
        "fastest guard stop [Hz] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in summary.itertuples():
        cells = [hz(r.slowest_good_hz), hz(r.fastest_bad_hz)]
        cells.append(f"{r.T_star_ms:.3g}" if r.T_star_ms == r.T_star_ms else "none")
        cells += [hz(r.slowest_holding_hz), hz(r.fastest_stop_hz)]
        lines.append(
            f"| {r.controller} | {r.mode} | {r.continuous_rms_e1:.4f} | " + " | ".join(cells) + " |"
        )
    return "\n".join(lines)


def hz(value) -> str:
    return "none" if value is None or value != value else f"{value:g}"


# ---------------------------------------------------------------------------- effects study
RANDOM = ("sensors", "network.loss")  # effects drawn from sim.seed: run once per seed
FINE = 2**30  # encoder counts per revolution that quantise nothing to speak of


def effects(rate: float, torque_limit: float, motor_lag: float, delay: float, loss: float):
    """(label, overrides) of each row: the ideal loops, each effect alone, all together, all but
    one, then the parts that interact: the sensors' two halves, the sensors with the limit."""
    ideal = [f"sim.control_rate={rate:g}"]
    sensors = ['sensors.preset="small-robot"']
    limit = [f"actuators.torque_limit={torque_limit:g}"]
    alone = {
        "sensors (small-robot)": sensors,
        f"torque limit {torque_limit:g} N m": limit,
        f"motor lag {1000 * motor_lag:g} ms": [f"actuators.motor_lag={motor_lag:g}"],
        f"network delay {1000 * delay:g} ms": [f"network.delay={delay:g}"],
        f"loss {100 * loss:g} % (Bernoulli)": [f"network.loss={loss:g}"],
    }
    everything = [s for sets in alone.values() for s in sets]
    rows = [("ideal continuous", []), (f"ideal {rate:g} Hz", ideal)]
    rows += [(label, ideal + sets) for label, sets in alone.items()]
    rows.append(("all together", ideal + everything))
    rows += [
        (f"all but {label}", ideal + [s for s in everything if s not in sets])
        for label, sets in alone.items()
    ]
    rows += [
        ("sensors: the encoders only", [*ideal, "sensors.encoder_counts=4096"]),
        ("sensors: lidar and IMU only", [*ideal, *sensors, f"sensors.encoder_counts={FINE}"]),
        ("sensors + torque limit", ideal + sensors + limit),
    ]
    return rows


def seeds_of(sets: list[str], seeds: int) -> range:
    return range(seeds) if any(s.startswith(RANDOM) for s in sets) else range(1)


def effects_study(run: Runner, kinds, rate, torque_limit, motor_lag, delay, loss, seeds: int):
    """(one row per controller, effect, seed and follower; the torque demand per controller)."""
    rows, demand = [], []
    for kind in kinds:
        for k, (label, sets) in enumerate(effects(rate, torque_limit, motor_lag, delay, loss)):
            for seed in seeds_of(sets, seeds):
                out = run(
                    f"{kind}: {label}, seed {seed}",
                    controller_override(kind) + sets + [f"sim.seed={seed}"],
                    keep=k == 0,
                )
                print(f"  {out.label}: {describe(out)} ({out.seconds:.1f} s)", flush=True)
                rows.append(
                    out.frame.reset_index().assign(
                        controller=kind, effect=label, seed=seed, failure=out.failure
                    )
                )
                if out.dataset is not None:
                    demand.append({"controller": kind, **torque_demand(out.dataset)})
    return pd.concat(rows, ignore_index=True), pd.DataFrame(demand)


def scan(run: Runner, kinds, rate: float, key: str, values) -> pd.DataFrame:
    """One effect alone at `rate`, `key` set to each of `values` (a row per controller, value)."""
    rows = []
    for kind in kinds:
        for value in values:
            sets = [f"sim.control_rate={rate:g}", f"{key}={value:g}"]
            out = run(f"{kind}: {key}={value:g}", controller_override(kind) + sets)
            print(f"  {out.label}: {describe(out)} ({out.seconds:.1f} s)", flush=True)
            rows.append(
                {
                    "controller": kind,
                    "value": value,
                    "rms_e1": out.fleet("rms_e1"),
                    "max_e1": out.fleet("max_e1", "max"),
                    "failure": out.failure,
                }
            )
    return pd.DataFrame(rows)


def scan_table(frame: pd.DataFrame, what: str) -> str:
    """Fleet RMS e1 / the largest follower max |e1| per value (rows) and controller (columns)."""
    kinds = list(dict.fromkeys(frame.controller))
    lines = [f"| {what} | " + " | ".join(kinds) + " |", "|" + "---|" * (len(kinds) + 1)]
    for value in sorted(frame.value.unique()):
        cells = []
        for kind in kinds:
            r = frame[(frame.controller == kind) & (frame.value == value)].iloc[0]
            cells.append(
                f"fails ({short(r.failure)})" if r.failure else f"{r.rms_e1:.4f} / {r.max_e1:.3f}"
            )
        lines.append(f"| {value:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def short(failure: str) -> str:
    """'stopped at 56.3 s (robot 4: ...)' -> 'stopped at 56.3 s, robot 4'."""
    head, _, rest = failure.partition(" (")
    return f"{head}, {rest.split(':')[0]}" if rest else head


def fleet_by_seed(rows: pd.DataFrame) -> pd.DataFrame:
    """Per seed: fleet means (RMS, effort) and maxima (max |e|, peak |τ|) over the followers."""
    return rows.groupby("seed").agg(
        rms_e1=("rms_e1", "mean"),
        rms_e2=("rms_e2", "mean"),
        max_e1=("max_e1", "max"),
        max_e2=("max_e2", "max"),
        effort=("effort", "mean"),
        peak_tau=("peak_tau", "max"),
    )


def spread(values: pd.Series, fmt: str) -> str:
    """The mean, with [min, max] over seeds when there are several."""
    text = format(values.mean(), fmt)
    return text if len(values) == 1 else f"{text} [{values.min():{fmt}}, {values.max():{fmt}}]"


def effects_table(frame: pd.DataFrame, kind: str) -> str:
    """Fleet metrics of one controller: means over the followers (RMS, effort), maxima over them
    (max |e|, peak |τ|), then the mean over seeds ([min, max] of RMS e1). Effort and peak are of
    the commanded torque (the result's tau)."""
    lines = [
        "| effect | RMS e1 [m] | RMS e2 [rad] | max \\|e1\\| [m] | max \\|e2\\| [rad] | "
        "effort [N² m² s] | peak \\|τ\\| [N m] | RMS e1 / ideal 100 Hz |",
        "|---|---|---|---|---|---|---|---|",
    ]
    rows = frame[frame.controller == kind]
    order = list(dict.fromkeys(rows.effect))
    ideal = fleet_by_seed(rows[rows.effect == order[1]]).rms_e1.mean()
    for effect in order:
        r = rows[rows.effect == effect]
        f = fleet_by_seed(r)
        cells = [
            spread(f.rms_e1, ".4f"),
            f"{f.rms_e2.mean():.4f}",
            f"{f.max_e1.max():.3f}",
            f"{f.max_e2.max():.3f}",
            f"{f.effort.mean():.3g}",
            f"{f.peak_tau.max():.0f}",
            f"{f.rms_e1.mean() / ideal:.2f}x",
        ]
        failed = r.groupby("seed").failure.first()
        failed = failed[failed != ""]
        if len(failed):
            cells[-1] = f"{len(failed)}/{len(f)} runs fail: {short(failed.iloc[0])}"
        lines.append(f"| {effect} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def effects_overview(frame: pd.DataFrame) -> str:
    """Fleet RMS e1 per effect (rows) and controller (columns)."""
    kinds = list(dict.fromkeys(frame.controller))
    lines = ["| effect | " + " | ".join(kinds) + " |", "|" + "---|" * (len(kinds) + 1)]
    for effect in dict.fromkeys(frame.effect):
        cells = []
        for kind in kinds:
            r = frame[(frame.controller == kind) & (frame.effect == effect)]
            failed = (r.groupby("seed").failure.first() != "").sum()
            text = spread(fleet_by_seed(r).rms_e1, ".4f")
            cells.append(text + (f" ({failed} failed)" if failed else ""))
        lines.append(f"| {effect} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def torque_demand(ds) -> dict:
    """What a run asks of each wheel (|τ| over followers and wheels): the start-up peak and the
    steady state."""
    followers = [int(r) for r in ds.robot.values if int(ds.leader.sel(robot=r)) >= 0]
    tau = np.abs(ds.tau.sel(robot=followers))
    start, steady = tau.where(ds.time <= 2.0), tau.where(ds.time >= 10.0)
    return {
        "peak_0_2s": float(start.max()),
        "steady_mean": float(steady.mean()),
        "steady_p99": float(steady.quantile(0.99)),
        "steady_peak": float(steady.max()),
    }


def demand_table(frame: pd.DataFrame) -> str:
    lines = [
        "| controller | peak \\|τ\\|, t ≤ 2 s | mean \\|τ\\|, t ≥ 10 s | 99th pct, t ≥ 10 s | "
        "peak, t ≥ 10 s |",
        "|---|---|---|---|---|",
    ]
    for r in frame.itertuples():
        lines.append(
            f"| {r.controller} | {r.peak_0_2s:.0f} | {r.steady_mean:.1f} | "
            f"{r.steady_p99:.0f} | {r.steady_peak:.0f} |"
        )
    return "\n".join(lines)


# ------------------------------------------------------------------------------------- main
def arguments() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--study", choices=("rate", "effects", "all"), default="all")
    p.add_argument("--controllers", default=",".join(CONTROLLERS))
    p.add_argument("--modes", default=",".join(MODES), help="sim.controller_update values")
    p.add_argument("--rates", default=",".join(f"{r:g}" for r in RATES), help="[Hz], descending")
    p.add_argument("--bisect", type=int, default=4, help="bisection steps after the grid")
    p.add_argument("--tolerance", type=float, default=1.2, help="RMS e1 / continuous that holds")
    p.add_argument("--rate", type=float, default=100.0, help="[Hz] of the effects study")
    p.add_argument("--torque-limit", type=float, default=50.0, help="[N m] per wheel")
    p.add_argument("--motor-lag", type=float, default=0.01, help="[s]")
    p.add_argument("--delay", type=float, default=0.05, help="[s]")
    p.add_argument("--loss", type=float, default=0.1, help="Bernoulli loss rate")
    p.add_argument("--limits", default="25,50,75,100,150,200,300", help="[N m] scanned alone")
    p.add_argument("--lags", default="0.002,0.005,0.01,0.02", help="[s] motor lags scanned alone")
    p.add_argument("--seeds", type=int, default=3, help="sim.seed values of the noisy effects")
    return p.parse_args()


def main() -> None:
    args = arguments()
    args.out.mkdir(parents=True, exist_ok=True)
    px.enable_compilation_cache()
    run = Runner(args.out / "cache.jsonl")
    kinds = args.controllers.split(",")
    sections, start = [], time.perf_counter()
    if args.study in ("rate", "all"):
        rates = tuple(sorted(numbers(args.rates), reverse=True))
        runs, summary = rate_study(
            run, kinds, args.modes.split(","), rates, args.bisect, args.tolerance
        )
        runs.to_csv(args.out / "rates.csv", index=False)
        summary.to_csv(args.out / "thresholds.csv", index=False)
        sections += [
            "## Fleet RMS e1 [m] against the control rate (ratio to continuous; "
            f"✗: beyond {args.tolerance:g}x)",
            rate_table(runs, args.tolerance),
            "## T* per controller",
            threshold_table(summary),
        ]
    if args.study in ("effects", "all"):
        frame, demand = effects_study(
            run,
            kinds,
            args.rate,
            args.torque_limit,
            args.motor_lag,
            args.delay,
            args.loss,
            args.seeds,
        )
        demand.to_csv(args.out / "torque_demand.csv", index=False)
        frame.to_csv(args.out / "effects.csv", index=False)
        limits = scan(run, kinds, args.rate, "actuators.torque_limit", numbers(args.limits))
        limits.to_csv(args.out / "limits.csv", index=False)
        lags = scan(run, kinds, args.rate, "actuators.motor_lag", numbers(args.lags))
        lags.to_csv(args.out / "lags.csv", index=False)
        sections += [
            "## Torque per wheel the ideal continuous run asks for [N m]",
            demand_table(demand),
            f"## Fleet RMS e1 [m] at {args.rate:g} Hz, each effect",
            effects_overview(frame),
            f"## Torque limit alone at {args.rate:g} Hz: fleet RMS e1 [m] / max |e1| [m]",
            scan_table(limits, "torque limit [N m]"),
            f"## Motor lag alone at {args.rate:g} Hz: fleet RMS e1 [m] / max |e1| [m]",
            scan_table(lags, "motor lag [s]"),
        ]
        for kind in kinds:
            sections += [
                f"## {kind}: fleet metrics (t ≥ 10 s; effort and peak over the run)",
                effects_table(frame, kind),
            ]
    text = "\n\n".join(sections) + "\n"
    (args.out / "hardware_study.md").write_text(text)
    print("\n" + text)
    print(f"({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
