"""The cost of the safety filter (docs/safety.md): the planar QP alone (vmapped), and the whole
sampled run, per step and in all: `tree-20-obstacles` (100 Hz, 30 obstacles) with the filter
against the same run without it, in one process (best of `repeats` after compilation). Both
runs record the clearances.

    python benchmarks/bench_safety.py [--horizon 20] [--repeats 3]

Run on demand (not part of the tests); numbers go to the README. Target: a filtered sampled
run at most 1.5x the unfiltered one.
"""

from __future__ import annotations

import argparse
import time

from phalanx._config import set_process_defaults

set_process_defaults()  # the XLA flags of the phalanx command

import jax
import jax.numpy as jnp
import numpy as np

import phalanx as px
from phalanx._simulation import run_trajectory
from phalanx.safety import solve_planar_qp


def timed(fn, repeats: int) -> tuple[float, float]:
    """(first call, best of `repeats` later calls) [s]."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return first, best


def qp_throughput(batch: int = 100_000) -> float:
    """[us] per planar QP of 6 rows, `batch` random instances vmapped in one compiled call."""
    rng = np.random.default_rng(0)
    u = jnp.asarray(rng.normal(size=(batch, 2)) * 10)
    g = jnp.asarray(rng.normal(size=(batch, 6, 2)))
    b = jnp.asarray(rng.normal(size=(batch, 6)))
    active = jnp.ones((batch, 6), bool)
    solve = jax.jit(jax.vmap(solve_planar_qp))
    _, best = timed(lambda: solve(u, g, b, active).u, 3)
    return best / batch * 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--horizon", type=float, default=20.0, help="simulated seconds")
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    scn = px.load_scenario("tree-20-obstacles", [f"sim.t_final={args.horizon}"])
    with jax.enable_x64(True):
        filtered = px.build(scn)
        plain = px.build(scn.replace({"safety": None}))
        qp_us = qp_throughput()
        c0, base = timed(lambda: run_trajectory(plain).ts, args.repeats)
        c1, safe = timed(lambda: run_trajectory(filtered).ts, args.repeats)
    n = len(filtered.loop.followers)
    events = round(args.horizon * 100)
    print(f"one planar QP of 6 rows: {qp_us:.2f} us (100000 vmapped in one call)")
    print(f"tree-20-obstacles, {args.horizon:g} s at 100 Hz without the filter: first "
          f"{c0:.2f} s, best {base:.3f} s")  # fmt: skip
    print(f"... with the filter: first {c1:.2f} s, best {safe:.3f} s ({safe / base:.2f}x); "
          f"the filter costs {(safe - base) / events * 1e6:.0f} us per 10 ms step of {n} "
          f"followers")  # fmt: skip


if __name__ == "__main__":
    main()
