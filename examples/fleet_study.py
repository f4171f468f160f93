"""Robots as processes on a real network (docs/findings.md, section 8): paper-sine at 100 Hz
under the paper's attack in process, on the wire without keys, with keys, with a stolen key,
and under the attacks a MAC does not stop (replay, delay, denial of service), in lockstep mode.

    python examples/fleet_study.py --out runs/fleet-study             # the table as markdown
    python examples/fleet_study.py --out runs/fleet-study --t-final 20

Per case: the fleet RMS e1 over t >= 10 s (the mean over the followers of each follower's RMS
e1, as in findings.md section 6), the largest |e1|, the largest age of the leader data a
follower used (packet_age), and the frames accepted and rejected (by reason) over all links.
Writes OUT/<case>/result.nc and OUT/fleet_study.md. Only phalanx's public API is used.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import phalanx as px

CASES = [  # (name, what, run_fleet keywords; None: the in-process run)
    ("in-process", "the paper's attack in process (eq. 5)", None),
    ("clean", "no attacker, keys", {}),
    ("wire-no-keys", "forged frames, no authentication", {"attacker": "forge", "insecure": True}),
    ("forge-keys", "forged frames, keys: dropped", {"attacker": "forge"}),
    ("stolen-key", "forged frames with the stolen keys", {"attacker": "forge",
                                                         "stolen_key": True}),
    ("replay-keys", "frames 1 s old in place of each frame, keys", {"attacker": "replay",
                                                                    "lag": 1.0}),
    ("replay-window", "frames 0.2 s old (inside max_age and the window), keys",
     {"attacker": "replay", "lag": 0.2}),
    ("delay-keys", "every frame held 0.1 s, keys", {"attacker": "delay", "delay": 0.1}),
    ("drop-keys", "denial of service on every attacked link, keys", {"attacker": "drop"}),
]  # fmt: skip


def row(name: str, what: str, ds, wall: float) -> dict:
    fol = ds.where(ds.leader >= 0, drop=True)
    late = fol.e1.where(fol.time >= 10.0)
    rms = float(np.sqrt((late**2).mean("time")).mean())
    out = {"case": name, "what": what, "status": ds.attrs["status"], "rms_e1": rms,
           "max_e1": float(np.abs(fol.e1).max()), "wall": wall}  # fmt: skip
    if "packet_age" in fol:
        last = fol.isel(time=-1)
        out["max_age"] = float(fol.packet_age.max())
        out["accepted"] = int(last.messages_accepted.sum())
        for reason in ("forged", "replayed", "stale", "malformed"):
            out[reason] = int(last.messages_rejected.sel(reason=reason).sum())
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/fleet-study"))
    parser.add_argument("--t-final", type=float, default=80.0)
    args = parser.parse_args()
    px.enable_compilation_cache()
    scn = px.load_scenario(
        "paper-sine", set={"sim.t_final": args.t_final, "sim.control_rate": 100.0}
    )
    keys = args.out / "keys"
    if not keys.exists():
        px.write_keys(keys, [(e.leader, e.follower) for e in scn.formation.edges])
    rows = []
    for name, what, kwargs in CASES:
        t = time.perf_counter()
        done = args.out / name / "result.nc"
        if done.exists():  # kept from an earlier call (delete it after an engine change)
            rows.append(row(name, what, px.open_result(done), float("nan")))
            continue
        try:
            if kwargs is None:
                ds = px.simulate(scn)
            else:
                if not kwargs.get("insecure"):
                    kwargs = {"keys": keys, **kwargs}
                ds = px.run_fleet(scn, logs=args.out / name / "logs", **kwargs)
        except px.SimulationError as exc:
            ds = exc.dataset
        wall = time.perf_counter() - t
        (args.out / name).mkdir(parents=True, exist_ok=True)
        px.save(ds, args.out / name / "result.nc")
        rows.append(row(name, what, ds, wall))
        print(rows[-1], flush=True)
    head = ("| case | what | status | RMS e1 [m] (t >= 10 s) | max abs e1 [m] | max age [s] | "
            "accepted | forged | replayed | stale |")  # fmt: skip
    lines = [head, "|" + "---|" * 10]
    for r in rows:
        cells = [r["case"], r["what"], r["status"], f"{r['rms_e1']:.4f}", f"{r['max_e1']:.3f}"]
        if "max_age" in r:
            cells += [f"{r['max_age']:.2f}", str(r["accepted"]), str(r["forged"]),
                      str(r["replayed"]), str(r["stale"])]  # fmt: skip
        else:
            cells += ["-"] * 5
        lines.append("| " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    (args.out / "fleet_study.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
