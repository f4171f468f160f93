"""The safety filter's study (docs/safety.md; docs/findings.md section 10).

    python examples/safety_study.py [--out runs/safety] [--skip-crash] [--skip-scenarios]
        [--budgets 0.5,1.0] [--iterations 6]

1. The bundled safe-formation scenarios, filter off and on, without attack and under a
   false-data attack on every link of the root leader (v: 1.0 sin(2 pi 0.1 t) m/s,
   omega: 1.0 cos(2 pi 0.1 t) rad/s, as tree-20's first two attacks): contacts, least
   clearance, time in contact, the fleet RMS e1 over the second half, the filter's mean
   effort and whether the run finished.
2. The crash attack (`objective="min_distance"`): on the 12 s, three-robot scenario of
   tests/safety/test_filter.py (two followers 1.77 m apart behind the leader, a disc and a
   wall), the attacker on the root's links, budgets |a_v| = |a_omega| <= B, filter off and on,
   for the secure and the secure-hardened controller. One restart of --iterations from no
   attack: an upper bound on the least clearance an attacker reaches.

Writes OUT/scenarios.csv and OUT/crash.csv and prints both tables.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd

import phalanx as px
from phalanx.scenario._load import validate_scenario

ATTACK = [
    {"transmitter": 0, "field": "v",
     "signal": {"kind": "sine", "amplitude": 1.0, "frequency": 0.1}},
    {"transmitter": 0, "field": "omega",
     "signal": {"kind": "cosine", "amplitude": 1.0, "frequency": 0.1}},
]  # fmt: skip

CRASH = {
    "name": "crash-study",
    "sim": {"t_final": 12.0, "sample_rate": 50.0},
    "robots": [
        {"id": 0, "pose": [0.0, 0.0, 0.0], "radius": 0.5},
        {"id": 1, "pose": [-3.0, 1.0, 0.0], "radius": 0.5},
        {"id": 2, "pose": [-3.0, -1.0, 0.0], "radius": 0.5},
    ],
    "leader": {"robot": 0, "v": [{"kind": "constant", "value": 0.5}]},
    "formation": {"l_d": 3.0, "sensor_offset": 0.3,
                  "edges": [{"leader": 0, "follower": 1, "psi_d": 0.3},
                            {"leader": 0, "follower": 2, "psi_d": -0.3}]},
    "obstacles": [{"kind": "circle", "center": [2.0, -2.2], "radius": 0.6},
                  {"kind": "wall", "points": [[0.0, 3.0], [6.0, 2.0]]}],
}  # fmt: skip


def summary(ds) -> dict:
    df = px.safety_metrics(ds)
    t1 = float(ds.time[-1])
    e1 = ds.e1.sel(time=slice(t1 / 2, None))
    return {
        "contacts": int(df.collisions.sum()) // 1,
        "min_clearance": float(df.min_distance.min()),
        "time_in_contact": float(df.time_unsafe.sum()),
        "rms_e1": float(np.sqrt(np.nanmean(e1.values**2))),
        "effort": float(df.filter_effort.mean()) if df.filter_effort.notna().any() else np.nan,
        "status": ds.attrs["status"] if not ds.attrs.get("failure") else ds.attrs["failure"],
    }


def run(scn):
    try:
        return px.simulate(scn)
    except px.SimulationError as exc:  # the samples up to the failure
        return exc.dataset if getattr(exc, "dataset", None) is not None else None


def scenarios() -> pd.DataFrame:
    rows = []
    for name in ("v-through-gap", "crossing-branches", "tree-20-obstacles"):
        for attacked in (False, True):
            for filt in (False, True):
                changes = {} if filt else {"safety": None}
                if attacked:
                    changes["attacks"] = ATTACK
                scn = px.load_scenario(name).replace(changes)
                t0 = time.time()
                ds = run(scn)
                row = {"scenario": name, "attack": "paper-like" if attacked else "none",
                       "filter": "on" if filt else "off", "seconds": time.time() - t0}  # fmt: skip
                row.update(summary(ds) if ds is not None else {"status": "no samples"})
                rows.append(row)
                print(row, flush=True)
    return pd.DataFrame(rows)


def crash(budgets: list[float], iterations: int) -> pd.DataFrame:
    rows = []
    for controller in ("secure", "secure-hardened"):
        for filt in (False, True):
            data = dict(CRASH, controller={"kind": controller})
            if filt:
                data["safety"] = {"kind": "barrier"}
            scn = validate_scenario(data, "crash-study")
            calm = summary(px.simulate(scn))["min_clearance"]
            for b in budgets:
                t0 = time.time()
                syn = px.synthesize_attack(
                    scn, objective="min_distance", budget=f"v={b},omega={b}", links="0",
                    objective_window=(0.0, 12.0), iterations=iterations, restarts=1, seed=0,
                )  # fmt: skip
                s = summary(syn.dataset)
                row = {"controller": controller, "filter": "on" if filt else "off",
                       "budget": b, "no_attack": calm, "min_clearance": s["min_clearance"],
                       "contacts": s["contacts"], "seconds": time.time() - t0}  # fmt: skip
                rows.append(row)
                print(row, flush=True)
    return pd.DataFrame(rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("runs/safety"))
    p.add_argument("--skip-crash", action="store_true")
    p.add_argument("--skip-scenarios", action="store_true")
    p.add_argument("--budgets", default="0.5,1.0")
    p.add_argument("--iterations", type=int, default=6)
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.skip_scenarios:
        table = scenarios()
        table.to_csv(args.out / "scenarios.csv", index=False)
        print(table.to_string(index=False, float_format=lambda x: f"{x:.3g}"))
    if not args.skip_crash:
        budgets = [float(b) for b in args.budgets.split(",")]
        table = crash(budgets, args.iterations)
        table.to_csv(args.out / "crash.csv", index=False)
        print(table.to_string(index=False, float_format=lambda x: f"{x:.3g}"))


if __name__ == "__main__":
    main()
