"""Single-run speed of `paper-sine`: compile time, run time, and the same run by the independent
NumPy/SciPy reference (tests/reference/), as a ratio measured in one process; and the stepping
floor (benchmarks/_floor.py): what diffrax alone costs for this run's steps and state size.

    python benchmarks/bench_single_run.py [--horizon 80] [--repeats 3] [--reference-horizon 80]

Run on demand (not part of the tests); numbers go to the README. The machine is shared and noisy:
the ratio is the number to compare across machines, and run times are the best of `repeats`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import numpy as np

from phalanx._config import set_process_defaults

set_process_defaults()  # the XLA flags and EQX_ON_ERROR of the phalanx command


jax.config.update("jax_enable_x64", True)  # the engine's float64, for the internals used here

import phalanx
from phalanx.scenario._build import build
from phalanx.scenario._load import load_scenario
from phalanx.sim._simulate import integrate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from reference.closed_loop_numpy import simulate_reference

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _floor import step_floor


def engine_run(built, horizon: float):
    return integrate(built.loop, built.y0, horizon, 100.0, built.settings, built.guards)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--horizon", type=float, default=80.0, help="simulated seconds (engine)")
    p.add_argument(
        "--reference-horizon", type=float, default=80.0, help="simulated seconds (NumPy)"
    )
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()

    built = build(load_scenario("paper-sine", [f"sim.t_final={args.horizon}"]))
    t0 = time.perf_counter()
    engine_run(built, args.horizon)  # compiles (no persistent cache here: measure it cold)
    first = time.perf_counter() - t0
    runs = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        traj = engine_run(built, args.horizon)
        runs.append(time.perf_counter() - t0)
    run = min(runs)
    compile_time = first - run

    h = args.reference_horizon
    ts = np.round(np.arange(int(h * 100) + 1) / 100.0, 12)
    t0 = time.perf_counter()
    simulate_reference(ts, attack="sine")
    ref_time = time.perf_counter() - t0
    engine_same = (
        min(_timed(lambda: engine_run(built, h)) for _ in range(args.repeats))
        if h != args.horizon
        else run
    )

    n_states = sum(leaf.size for leaf in jax.tree.leaves(built.y0))
    attempted = traj.num_steps + traj.num_rejected
    floor = step_floor(n_states, built.settings) * attempted

    print(f"phalanx {phalanx.__version__}, paper-sine")
    print(
        f"engine: compile {compile_time:.1f} s, run {run:.2f} s for {args.horizon:g} s "
        f"({traj.num_steps} steps; runs {', '.join(f'{r:.2f}' for r in runs)})"
    )
    print(f"reference (NumPy/SciPy DOP853, rtol 1e-9): {ref_time:.1f} s for {h:g} s")
    print(f"speed-up engine vs reference over {h:g} s: {ref_time / engine_same:.0f}x")
    print(
        f"stepping floor ({built.settings.method}, {n_states} states, {attempted} attempted steps, "
        f"a vector field that costs nothing): {floor:.2f} s = {floor / run:.0%} of the run; "
        f"{1e6 * floor / attempted:.0f} of {1e6 * run / attempted:.0f} us per step"
    )


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
