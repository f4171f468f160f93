"""The stealthy frontier (docs/detection.md; docs/findings.md section 9): how much damage an
attacker does while no detector alarms, against the false-alarm rate the detector is allowed.

    python examples/stealthy_frontier.py [--t-final 20] [--rates 1,3,10]
        [--detectors chi2,windowed-chi2,cusum] [--controllers secure,secure-hardened]
        [--iterations 15] [--lr 0.05] [--horizon 2] [--budget v=0.3,omega=0.3]
        [--out runs/frontier]

On paper-sine with the small-robot sensors at 100 Hz, shortened to --t-final seconds (the
objective: the fleet RMS e1 over its second half), for each controller:

1. attack-free streams of g on enough seeds for the lowest rate (3 expected alarms), and
   each detector calibrated to each rate on them (`px.calibrate_detector`, one set of runs);
2. the unconstrained worst case (`px.synthesize_attack`) and, per detector and rate, the
   worst undetected one (`stealthy=`): the same budget, start, iterations and gradient; the
   stealthy attack starts from no attack, the unconstrained one from the best sinusoid;
3. each found attack replayed (`simulate`): its objective, and its alarms (0 for a stealthy
   one, checked by simulation; more only where the attack-free run of the seed already
   alarms, so that no attack is undetected there: keep the rates low enough for the run's
   follower-hours).

Writes OUT/frontier.csv and OUT/frontier.png and prints the table as markdown.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

import phalanx as px
from phalanx.attack._objective import trace_of_dataset
from phalanx.attack._stealth import alarms_of
from phalanx.detection import recording, run_streams
from phalanx.detection._calibrate import MIN_EXPECTED_ALARMS, attack_free


def scenario(t_final: float, controller: str) -> px.Scenario:
    scn = px.load_scenario(
        "paper-sine",
        [f"sim.t_final={t_final}", "sim.control_rate=100", "sensors.preset=small-robot"],
    )
    if controller != scn.controller.kind:
        scn = scn.replace({"controller": {"kind": controller}})
    return scn


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t-final", type=float, default=20.0)
    ap.add_argument("--rates", default="1,3,10", help="false alarms per hour")
    ap.add_argument("--detectors", default="chi2,windowed-chi2,cusum")
    ap.add_argument("--controllers", default="secure,secure-hardened")
    ap.add_argument("--iterations", type=int, default=15)
    ap.add_argument("--lr", type=float, default=0.05)
    ap.add_argument("--horizon", type=float, default=2.0)
    ap.add_argument("--budget", default="v=0.3,omega=0.3")
    ap.add_argument("--out", type=Path, default=Path("runs/frontier"))
    args = ap.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    detectors = args.detectors.split(",")
    args.out.mkdir(parents=True, exist_ok=True)
    window = (args.t_final / 2.0, args.t_final)
    rows = []
    for controller in args.controllers.split(","):
        scn = scenario(args.t_final, controller)
        per_run = len(scn.formation.edges) * args.t_final / 3600.0  # follower-hours of a run
        runs = math.ceil(1.05 * MIN_EXPECTED_ALARMS / min(rates) / per_run)
        t0 = time.perf_counter()
        streams = run_streams(recording(attack_free(scn)), list(range(1, runs + 1)))
        print(f"{controller}: {runs} attack-free runs in {time.perf_counter() - t0:.0f} s",
              flush=True)  # fmt: skip
        common = dict(objective="rms_e1", objective_window=window, budget=args.budget,
                      iterations=args.iterations, restarts=1, learning_rate=args.lr,
                      horizon=args.horizon, seed=0)  # fmt: skip
        clean = px.simulate(attack_free(scn))
        t0 = time.perf_counter()
        free = px.synthesize_attack(scn, warm_start="sinusoid", **common)
        objective = free.problem.objective
        no_attack = float(objective(trace_of_dataset(clean)))
        base = {"controller": controller, "no_attack": no_attack}
        rows.append({**base, "detector": "none", "rate_per_hour": math.inf,
                     "threshold": math.nan, "damage": _value(free), "alarms": math.nan,
                     "scale": 1.0, "failure": free.failure,
                     "seconds": time.perf_counter() - t0})  # fmt: skip
        print(f"  unconstrained: {free.value}", flush=True)
        for kind in detectors:
            for rate in rates:
                cal = px.calibrate_detector(scn, kind, rate, streams=streams)
                spec = {"kind": kind, "threshold": cal.threshold}
                t0 = time.perf_counter()
                found = px.synthesize_attack(scn, stealthy=spec, **common)
                assert found.stealth is not None
                replay = alarms_of(px.simulate(found.scenario))
                assert replay == found.stealth.alarms  # the replay's alarms, again
                rows.append({**base, "detector": kind, "rate_per_hour": rate,
                             "threshold": cal.threshold, "damage": _value(found),
                             "alarms": replay, "scale": found.stealth.scale,
                             "failure": found.failure,
                             "seconds": time.perf_counter() - t0})  # fmt: skip
                print(f"  {kind} at {rate:g}/h (threshold {cal.threshold:.4g}): {found.value} "
                      f"alarms {replay} scale {found.stealth.scale:.3g}", flush=True)  # fmt: skip
    import pandas as pd

    df = pd.DataFrame(rows)
    df.to_csv(args.out / "frontier.csv", index=False)
    _figure(df, args.out / "frontier.png")
    cols = list(df.columns)
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for row in df.itertuples(index=False):
        print("| " + " | ".join(f"{v:.5g}" if isinstance(v, float) else str(v) for v in row)
              + " |")  # fmt: skip


def _value(found) -> float:
    """The replayed objective; NaN where the attack broke the formation (see `failure`)."""
    return math.nan if found.value is None else float(found.value)


def _figure(df, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    controllers = list(dict.fromkeys(df.controller))
    fig, axes = plt.subplots(1, len(controllers), figsize=(4.5 * len(controllers), 3.6),
                             squeeze=False, sharey=True)  # fmt: skip
    for ax, controller in zip(axes[0], controllers, strict=True):
        d = df[df.controller == controller]
        for kind in [k for k in dict.fromkeys(d.detector) if k != "none"]:
            k = d[d.detector == kind].sort_values("rate_per_hour")
            ax.plot(k.rate_per_hour, k.damage, marker="o", label=f"stealthy vs {kind}")
        free = d[d.detector == "none"].damage
        if len(free) and np.isfinite(free.iloc[0]):
            ax.axhline(free.iloc[0], color="k", ls="--", lw=1, label="unconstrained")
        ax.axhline(d.no_attack.iloc[0], color="0.6", ls=":", lw=1, label="no attack")
        ax.set_xscale("log")
        ax.set_xlabel("false alarms allowed [1/h]")
        ax.set_title(controller)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("fleet RMS e1, second half [m]")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


if __name__ == "__main__":
    main()
