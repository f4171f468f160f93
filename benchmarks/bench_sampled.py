"""Sampled-data control at 100 Hz against the continuous controller, 80 s `paper-sine`, in one
process: compile time, run time (best of `repeats`), and their ratio.

In sampled mode the controllers' 5,850 states change only at the sampling instants: the
integrator between instants carries the 25 numbers of the bodies (sim/_sampled.py), with one
RK4 step per 10 ms interval, inside one compiled scan per 1,024 events.

    python benchmarks/bench_sampled.py [--rate 100] [--horizon 80] [--repeats 3]

Run on demand (not part of the tests); numbers go to the README. Target: the 100 Hz run in at
most 1 s after compilation.
"""

from __future__ import annotations

import argparse
import time

from phalanx._config import set_process_defaults

set_process_defaults()  # the XLA flags of the phalanx command

import jax

import phalanx as px
from phalanx._simulation import run_trajectory


def timed(built, repeats: int) -> tuple[float, float, object]:
    """(first call, best of `repeats` later calls, the trajectory)."""
    t0 = time.perf_counter()
    traj = run_trajectory(built)
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        traj = run_trajectory(built)
        best = min(best, time.perf_counter() - t0)
    return first, best, traj


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--rate", type=float, default=100.0, help="control rate [Hz]")
    p.add_argument("--horizon", type=float, default=80.0, help="simulated seconds")
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    base = [f"sim.t_final={args.horizon}"]
    continuous = px.build(px.load_scenario("paper-sine", base))
    sampled = px.build(px.load_scenario("paper-sine", [*base, f"sim.control_rate={args.rate}"]))
    c_first, c_best, c_traj = timed(continuous, args.repeats)
    s_first, s_best, s_traj = timed(sampled, args.repeats)
    state = sum(x.size for x in jax.tree.leaves(sampled.y0))
    print(f"paper-sine, {args.horizon:g} s; state {state} numbers")
    print(f"continuous: first {c_first:.2f} s, run {c_best:.3f} s ({c_traj.num_steps} steps)")
    print(
        f"sampled {args.rate:g} Hz: first {s_first:.2f} s, run {s_best:.3f} s "
        f"({s_traj.num_steps} plant steps)"
    )
    print(f"ratio continuous / sampled: {c_best / s_best:.1f}x; target <= 1 s: "
          f"{'met' if s_best <= 1.0 else 'NOT met'}")  # fmt: skip


if __name__ == "__main__":
    main()
