"""Throughput of the batch engine (runs/s) vs vmap width and vs dask worker processes.

    python benchmarks/bench_batch.py [--t-final 8] [--widths 1,2,4,8,16,32] [--runs 32]

Runs are paper-sine with a random +-20 % m_b of robot 1 and a random attack phase (same structure,
different leaves, as in a Monte Carlo sweep). Compilation is excluded (one warm-up batch per
width). `loop` = the single-run `simulate` called in a Python loop; `vmap W` = `simulate_batch`
with W lanes; `dask P x vmap W` = P worker processes (LocalCluster, one thread each, XLA single
threaded), each task one batch. The numbers are in docs/sweeps.md.
"""

from __future__ import annotations

import argparse
import time

from phalanx._config import set_process_defaults

set_process_defaults()  # the XLA flags and EQX_ON_ERROR of the phalanx command

import jax

jax.config.update("jax_enable_x64", True)  # the engine's float64, for the internals used here

import numpy as np

import phalanx  # noqa: F401


def make_builts(n: int, t_final: float, seed: int = 0):
    from phalanx.scenario._build import build
    from phalanx.scenario._load import load_scenario

    rng = np.random.default_rng(seed)
    return [
        build(
            load_scenario(
                "paper-sine",
                [
                    f"sim.t_final={t_final}",
                    f"robots[1].params.m_b={30.0 * rng.uniform(0.8, 1.2)!r}",
                    f"attacks[0].signal.phase={rng.uniform(0, 2 * np.pi)!r}",
                ],
            )
        )
        for _ in range(n)
    ]


def run_loop(builts):
    from phalanx.sim._simulate import integrate

    for b in builts:
        integrate(b.loop, b.y0, b.t_final, b.sample_rate, b.settings, b.guards)


def run_batches(builts, width):
    from phalanx.sim._batch import simulate_batch

    b = builts[0]
    for k in range(0, len(builts), width):
        part = builts[k : k + width]
        simulate_batch(
            [x.loop for x in part], [x.y0 for x in part], b.t_final, b.sample_rate,
            b.settings, b.guards, width=width,
        )  # fmt: skip


def dask_task(seed: int, n: int, t_final: float, width: int) -> float:
    set_process_defaults()
    builts = make_builts(n, t_final, seed)
    t = time.perf_counter()
    if width == 1:
        run_loop(builts)
    else:
        run_batches(builts, width)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-final", type=float, default=8.0)
    ap.add_argument("--widths", default="1,2,4,8,16,32")
    ap.add_argument("--runs", type=int, default=32)
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--dask-widths", default="1,8")
    args = ap.parse_args()
    widths = [int(w) for w in args.widths.split(",") if w]
    print(f"paper-sine, t_final = {args.t_final} s, {args.runs} runs per measurement")
    builts = make_builts(args.runs, args.t_final)
    run_loop(builts[:1])  # compile
    t = time.perf_counter()
    run_loop(builts)
    dt = time.perf_counter() - t
    print(f"loop (simulate)      : {args.runs / dt:7.3f} runs/s  ({dt / args.runs:.3f} s/run)")
    for w in widths:
        tc = time.perf_counter()
        run_batches(builts[:w], w)  # compile + one batch
        tc = time.perf_counter() - tc
        n = max(w, (args.runs // w) * w)
        t = time.perf_counter()
        run_batches(builts[:n] if n <= len(builts) else make_builts(n, args.t_final), w)
        dt = time.perf_counter() - t
        print(f"vmap {w:3d}             : {n / dt:7.3f} runs/s  ({dt / n:.3f} s/run;"
              f" first batch incl. compile {tc:.1f} s)", flush=True)  # fmt: skip
    workers = [int(p) for p in args.workers.split(",") if p]
    if not workers:
        return
    from dask.distributed import Client, LocalCluster

    for p in workers:
        with (
            LocalCluster(n_workers=p, threads_per_worker=1, processes=True) as cluster,
            Client(cluster) as client,
        ):
            for w in [int(x) for x in args.dask_widths.split(",") if x]:
                client.run(dask_task, 0, w, args.t_final, w)  # warm up every worker
                per_task = w if w > 1 else 4
                n_tasks = max(p, args.runs // per_task)
                t = time.perf_counter()
                futs = [
                    client.submit(dask_task, 100 + k, per_task, args.t_final, w, pure=False)
                    for k in range(n_tasks)
                ]
                client.gather(futs)
                dt = time.perf_counter() - t
                n = n_tasks * per_task
                print(f"dask {p} x vmap {w:3d}     : {n / dt:7.3f} runs/s  ({n} runs)", flush=True)


if __name__ == "__main__":
    main()
