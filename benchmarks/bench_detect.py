"""The cost of on-board detection (docs/detection.md): 80 s `paper-sine` at 100 Hz with the
small-robot sensors, with a CUSUM detector in every follower's control step against the same
run without one, in one process (best of `repeats` after compilation), and the throughput of
the attack-free runs `phalanx calibrate` makes (seconds per run after the first).

    python benchmarks/bench_detect.py [--horizon 80] [--repeats 3] [--calibration-runs 20]

Run on demand (not part of the tests); numbers go to the README. Target: detection costs at
most 1.5x the run without it.
"""

from __future__ import annotations

import argparse
import time

from phalanx._config import set_process_defaults

set_process_defaults()  # the XLA flags of the phalanx command

import jax

import phalanx as px
from phalanx._simulation import run_trajectory
from phalanx.detection import recording, run_streams
from phalanx.detection._calibrate import attack_free


def timed(built, repeats: int) -> tuple[float, float]:
    """(first call, best of `repeats` later calls)."""
    t0 = time.perf_counter()
    run_trajectory(built)
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_trajectory(built)
        best = min(best, time.perf_counter() - t0)
    return first, best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--horizon", type=float, default=80.0, help="simulated seconds")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--calibration-runs", type=int, default=20)
    args = p.parse_args()
    scn = px.load_scenario(
        "paper-sine",
        [f"sim.t_final={args.horizon}", "sim.control_rate=100", "sensors.preset=small-robot"],
    )
    with jax.enable_x64(True):
        plain = px.build(scn)
        detected = px.build(scn.replace({"detector": {"kind": "cusum", "threshold": 25.0}}))
        c0, base = timed(plain, args.repeats)
        c1, with_detector = timed(detected, args.repeats)
    print(f"without detector: first {c0:.2f} s, best {base:.3f} s")
    print(f"with CUSUM:       first {c1:.2f} s, best {with_detector:.3f} s "
          f"({with_detector / base:.2f}x)")  # fmt: skip
    calib = recording(attack_free(scn.replace({"sim.t_final": 20.0})))
    t0 = time.perf_counter()
    run_streams(calib, [0])
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_streams(calib, list(range(1, args.calibration_runs + 1)))
    per_run = (time.perf_counter() - t0) / args.calibration_runs
    print(f"calibration runs (20 s, every sample recorded): first {first:.2f} s, then "
          f"{per_run:.3f} s per run")  # fmt: skip


if __name__ == "__main__":
    main()
