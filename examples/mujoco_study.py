"""A robot body from a physics engine (docs/findings.md, section 7): paper-sine at 100 Hz on the
MuJoCo robot, how much floor friction each controller needs, how much the wheels slip, and
attacks synthesized on the analytic model replayed on the body.

    python examples/mujoco_study.py --out runs/mujoco                  # friction study
    python examples/mujoco_study.py --out runs/mujoco --study attack --controllers \\
        secure,sliding-mode --attack sliding-mode=runs/attack-sm/sliding-mode/attack.toml

Friction study: per controller, the torque plant of eqs. (2)-(3) at 100 Hz (the analytic
reference), then the MuJoCo body at each floor friction of a descending grid, then
`--bisect` geometric bisections between the lowest friction at which the formation holds
(every higher one holding too) and the next one down. A run holds when it ends without a guard
stop and its fleet RMS e1 (the mean over the followers of phalanx.metrics' rms_e1, t >= 10 s,
as in findings.md sections 1-2 and 6) is within `--tolerance` (2x) of the torque plant's.
Also the torque plant with m_b changed by +-0.01 %, which shows how well defined the reference
is.

Slip is measured directly: the result file does not record the wheel rates, so this script
wraps MujocoWorld.step (a private class: the measurement hook of an example, not an API) and
reads, after each 10 ms interval, each follower's wheel surface speeds r phi' against the
speeds v +- R omega of the chassis at the wheels. Per follower: the RMS of the slip speed over
both wheels for t >= 10 s, the largest over the run, and the share of the intervals after
10 s in which a wheel slips by more than 1 cm/s.

Attack study: paper-sine as is with each of `--controllers`, and each given attack.toml
(written by `phalanx attack`) with the controller it was found for: continuous (as the search
measured it), the torque plant at 100 Hz, and the MuJoCo body at 100 Hz at frictions 5 and 1.

Writes OUT/friction.csv, OUT/attack.csv and OUT/mujoco_study.md (the tables printed);
OUT/cache.jsonl keeps every run's numbers, so a second call recomputes nothing (delete it after
an engine change).
"""

from __future__ import annotations

import argparse
import json
import math
import time
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

import phalanx as px
from phalanx.plants import _mujoco

SCENARIO = "paper-sine"
OWN_KIND = "secure"
CONTROLLERS = ("secure", "secure-hardened", "sliding-mode")
FRICTIONS = (10.0, 5.0, 2.0, 1.0, 0.7, 0.5, 0.3, 0.2, 0.1, 0.05)
RATE = 100.0
T_WINDOW = 10.0  # [s], the paper's window starts here
SLIPPING = 0.01  # [m/s], a wheel counts as slipping above this


# ------------------------------------------------------------------ the slip measurement hook
class SlipMeter:
    """Wraps MujocoWorld.step; per call, the slip speed of every wheel after the interval."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, np.ndarray]] = []  # (time at the end, (G, 2) slip [m/s])
        self.clock = 0.0
        self._original = _mujoco.MujocoWorld.step

    def __enter__(self):
        meter = self

        def step(world, states, commands, disturbances, dt):
            new = meter._original(world, states, commands, disturbances, dt)
            meter.clock += dt
            meter.rows.append((meter.clock, wheel_slip(world, new)))
            return new

        _mujoco.MujocoWorld.step = step
        return self

    def __exit__(self, *exc) -> None:
        _mujoco.MujocoWorld.step = self._original

    def summary(self) -> dict[str, list[float]]:
        """Per follower of the group (its order): RMS slip t >= T_WINDOW, max slip, share."""
        if not self.rows:
            return {}
        t = np.array([r[0] for r in self.rows])
        s = np.abs(np.stack([r[1] for r in self.rows]))  # (calls, G, 2)
        late = t >= T_WINDOW
        if not late.any():
            return {"max_slip": s.max(axis=(0, 2)).tolist()}
        return {
            "rms_slip": np.sqrt(np.mean(s[late] ** 2, axis=(0, 2))).tolist(),
            "max_slip": s.max(axis=(0, 2)).tolist(),
            "slipping": (s[late] > SLIPPING).any(axis=2).mean(axis=0).tolist(),
        }


def wheel_slip(world, state) -> np.ndarray:
    """(G, 2): r phi' - (v + R omega) for the right wheel, r phi' - (v - R omega) for the left."""
    radius, half_track = wheel_geometry(world)
    g = world.n_robots
    qpos = np.reshape(state.qpos, (g, _mujoco.NQ))
    qvel = np.reshape(state.qvel, (g, _mujoco.NV))
    w, x, y, z = qpos[:, 3:7].T
    heading = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], -1)
    up = np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)
    v = np.sum(heading * qvel[:, 0:3], -1)
    omega = np.sum(up * qvel[:, 3:6], -1)  # the body-frame rates projected on world z
    return np.stack(
        [
            radius * qvel[:, 6] - (v + half_track * omega),
            radius * qvel[:, 7] - (v - half_track * omega),
        ],
        -1,
    )


_GEOMETRY: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def wheel_geometry(world) -> tuple[np.ndarray, np.ndarray]:
    """Per robot of the model: the wheel's contact-sphere radius r and the half track R."""
    key = id(world.model)
    if key not in _GEOMETRY:
        m = world.model
        radius, half_track = [], []
        for k in range(world.n_robots):
            right = m.body(f"r{k}_right")
            half_track.append(-float(right.pos[1]))  # the right wheel sits at y = -R
            spheres = [i for i in range(m.ngeom) if m.geom_bodyid[i] == right.id
                       and m.geom_type[i] == 2]  # mjGEOM_SPHERE  # fmt: skip
            radius.append(float(m.geom_size[spheres[0]][0]))
        _GEOMETRY[key] = (np.array(radius), np.array(half_track))
    return _GEOMETRY[key]


# ------------------------------------------------------------------------------ running
class Runner:
    """paper-sine with overrides; a guard stop is an outcome. Cached in OUT/cache.jsonl."""

    def __init__(self, cache: Path):
        self.cache = cache
        self.known = {}
        if cache.exists():
            for line in cache.read_text().splitlines():
                entry = json.loads(line)
                self.known[entry["key"]] = entry

    def __call__(self, overrides: Sequence[str], source: str = SCENARIO) -> dict:
        key = json.dumps([source, *overrides])
        if key in self.known:
            return self.known[key]
        start = time.perf_counter()
        failure, stop = "", {}
        with SlipMeter() as meter:
            try:
                ds = px.simulate(px.load_scenario(source, list(overrides)))
            except px.SimulationError as exc:
                ds = exc.dataset
                failure = f"robot {exc.robot} at {exc.time:.2f} s ({exc.quantity})"
                stop = {"stop_time": exc.time, "stop_robot": exc.robot}
        seconds = time.perf_counter() - start
        rms = {}
        if float(ds.time[-1]) >= 20.0:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", px.MetricWarning)
                rms = {str(k): float(v) for k, v in px.metrics(ds)["rms_e1"].items()}
        entry = {"key": key, "rms_e1": rms, "failure": failure, **stop, "seconds": seconds,
                 **meter.summary()}  # fmt: skip
        with self.cache.open("a") as f:
            f.write(json.dumps(entry) + "\n")
        self.known[key] = entry
        print(f"  {' '.join(overrides)}: {describe(entry)} ({seconds:.1f} s)", flush=True)
        return entry


def fleet(entry: dict) -> float:
    values = list(entry["rms_e1"].values())
    return float(np.mean(values)) if values else math.nan


def describe(entry: dict) -> str:
    text = f"fleet RMS e1 {fleet(entry):.4f} m"
    return f"{text}, stopped: {entry['failure']}" if entry["failure"] else text


def controller(kind: str) -> list[str]:
    return [] if kind == OWN_KIND else [f'controller={{kind="{kind}"}}']


def sampled() -> list[str]:
    return [f"sim.control_rate={RATE:g}"]


def body(friction: float) -> list[str]:
    return ["plant.kind=mujoco", f"plant.friction={friction:g}"]


# ------------------------------------------------------------------------ friction study
def friction_study(run: Runner, kinds, frictions, tolerance: float, steps: int) -> pd.DataFrame:
    rows = []
    for kind in kinds:
        ref = run(controller(kind) + sampled())
        reference = fleet(ref)
        rows.append(row(kind, "torque", math.nan, ref, reference))
        if kind == OWN_KIND:
            for m_b in ("30.003", "29.997"):
                probe = run(controller(kind) + sampled() + [f"robot_params.m_b={m_b}"])
                rows.append(row(kind, f"torque, m_b = {m_b}", math.nan, probe, reference))

        def probe(mu: float, kind=kind, reference=reference) -> bool:
            entry = run(controller(kind) + sampled() + body(mu))
            rows.append(row(kind, "mujoco", mu, entry, reference))
            return not entry["failure"] and fleet(entry) <= tolerance * reference

        verdicts = [probe(mu) for mu in frictions]
        good = None
        for mu, ok in zip(frictions, verdicts, strict=True):
            if not ok:
                break
            good = mu
        if good is not None and good != frictions[-1]:
            bad = frictions[frictions.index(good) + 1]
            for _ in range(steps):
                mid = float(f"{math.sqrt(good * bad):.2g}")
                if mid in (good, bad):
                    break
                if probe(mid):
                    good = mid
                else:
                    bad = mid
    frame = pd.DataFrame(rows)
    return frame.sort_values(["controller", "plant", "friction"], ascending=[True, False, False])


def row(kind: str, plant: str, mu: float, entry: dict, reference: float) -> dict:
    out = {"controller": kind, "plant": plant, "friction": mu, "fleet_rms_e1": fleet(entry),
           "ratio": fleet(entry) / reference, "failure": entry["failure"],
           "seconds": entry["seconds"]}  # fmt: skip
    for k, v in entry["rms_e1"].items():
        out[f"rms_e1_{k}"] = v
    for name in ("rms_slip", "max_slip", "slipping"):
        for i, v in enumerate(entry.get(name, [])):
            out[f"{name}_{i + 1}"] = v  # the group's order: followers 1..4 of paper-sine
    return out


def friction_table(frame: pd.DataFrame, tolerance: float) -> str:
    lines = [
        f"Fleet RMS e1 [m], t >= 10 s, 80 s at {RATE:g} Hz; ratio to the torque plant; "
        f"holds: no guard stop and within {tolerance:g}x.",
        "",
        "| controller | plant | friction | fleet RMS e1 | / torque | guard stop | RMS slip, "
        "t >= 10 s [m/s], worst follower | max slip [m/s] | intervals slipping > 1 cm/s, "
        "worst follower |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in frame.itertuples():
        slip = [getattr(r, f"rms_slip_{i}", math.nan) for i in range(1, 5)]
        peak = [getattr(r, f"max_slip_{i}", math.nan) for i in range(1, 5)]
        share = [getattr(r, f"slipping_{i}", math.nan) for i in range(1, 5)]
        mu = "" if math.isnan(r.friction) else f"{r.friction:g}"
        lines.append(
            f"| {r.controller} | {r.plant} | {mu} | {r.fleet_rms_e1:.4f} | {r.ratio:.2f} | "
            f"{r.failure or '-'} | {fmt(np.nanmax(slip), '.4f')} | {fmt(np.nanmax(peak), '.3f')} "
            f"| {fmt(100 * np.nanmax(share), '.1f', '%')} |"
        )
    return "\n".join(lines)


def fmt(value: float, spec: str, unit: str = "") -> str:
    return "" if value is None or not np.isfinite(value) else f"{value:{spec}}{unit}"


# -------------------------------------------------------------------------- attack study
def attack_study(run: Runner, attacks: dict[str, str], kinds: Sequence[str]) -> pd.DataFrame:
    """The paper's attack on each of `kinds`, and each synthesized attack (kind -> path)."""
    rows = []
    cases = [(kind, "the paper's", SCENARIO, controller(kind)) for kind in kinds]
    cases += [(kind, "synthesized", path, []) for kind, path in attacks.items()]
    for kind, what, source, base in cases:
        for plant, extra in (
            ("continuous, torque", []),
            ("100 Hz, torque", sampled()),
            ("100 Hz, mujoco friction 5", sampled() + body(5.0)),
            ("100 Hz, mujoco friction 1", sampled() + body(1.0)),
        ):
            entry = run(base + extra, source=source)
            rows.append({"controller": kind, "attack": what, "plant": plant,
                         "fleet_rms_e1": fleet(entry), "failure": entry["failure"],
                         **{f"rms_e1_{k}": v for k, v in entry["rms_e1"].items()}})  # fmt: skip
    return pd.DataFrame(rows)


def attack_table(frame: pd.DataFrame) -> str:
    lines = [
        "| controller | attack | plant | fleet RMS e1 [m] | guard stop |",
        "|---|---|---|---|---|",
    ]
    for r in frame.itertuples():
        lines.append(
            f"| {r.controller} | {r.attack} | {r.plant} | {r.fleet_rms_e1:.4f} | "
            f"{r.failure or '-'} |"
        )
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("runs/mujoco"))
    p.add_argument("--study", choices=("friction", "attack"), default="friction")
    p.add_argument("--controllers", default=",".join(CONTROLLERS))
    p.add_argument("--frictions", default=",".join(f"{f:g}" for f in FRICTIONS))
    p.add_argument("--tolerance", type=float, default=2.0)
    p.add_argument("--bisect", type=int, default=2, help="bisection steps near the break")
    p.add_argument("--attack", action="append", default=[], metavar="KIND=PATH",
                   help="an attack.toml, the controller it was found for (repeatable)")  # fmt: skip
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    run = Runner(args.out / "cache.jsonl")
    report = args.out / "mujoco_study.md"
    if args.study == "friction":
        frictions = tuple(float(v) for v in args.frictions.split(","))
        frame = friction_study(run, args.controllers.split(","), frictions, args.tolerance,
                               args.bisect)  # fmt: skip
        frame.to_csv(args.out / "friction.csv", index=False)
        text = friction_table(frame, args.tolerance)
    else:
        attacks = dict(a.split("=", 1) for a in args.attack)
        frame = attack_study(run, attacks, args.controllers.split(","))
        frame.to_csv(args.out / "attack.csv", index=False)
        text = attack_table(frame)
    print(text)
    with report.open("a") as f:
        f.write(f"## {args.study}\n\n{text}\n\n")


if __name__ == "__main__":
    main()
