"""Throughput of batched sampled-data runs (runs/s) against the vmap width and the dask worker
count, for paper-mc at 100 Hz, and the wall time of its 1,000 draws.

    python benchmarks/bench_sampled_batch.py [--horizon 80] [--widths 1,4,10,16] [--cell 0]
        [--workers 1,2] [--dask-runs 40] [--full]

`width W` = `simulate_sampled_batch` with W lanes in this process, draws of one paper-mc cell
(`--cell`: 0 secure, 1 dsc-rbfn, 2 kinematic, 3 sliding-mode), compilation excluded (one
warm-up batch per width); each row is timed right after the width-1 reference (the single-run
engine, `simulate`'s program) and reported as a ratio to it, since the machine may be shared.
`dask P x W` = `run_sweep` of the first `--dask-runs` draws of every cell of paper-mc with
`--set sim.control_rate=100`, on P worker processes with sampled_batch_width W (build, metrics,
traces and store included; compilation included, from the persistent cache after the first
row). `--full` also times the whole sweep, as `phalanx sweep paper-mc --out DIR --set
sim.control_rate=100` runs it (2 workers). Run on demand; the numbers are in docs/sweeps.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

from phalanx._config import set_process_defaults

set_process_defaults()  # the XLA flags and EQX_ON_ERROR of the phalanx command

import jax

jax.config.update("jax_enable_x64", True)  # the engine's float64, for the internals used here

import phalanx  # noqa: F401

SET = ["sim.control_rate=100"]


def plan_of(horizon: float | None, samples: int | None = None, width: int | None = None):
    from phalanx.sweep._spec import load_sweep

    extra = [*SET, f"sim.t_final={horizon}"] if horizon else SET
    plan = load_sweep("paper-mc", set=extra)
    update = {}
    if samples is not None:
        update["samples"] = samples
    if width is not None:
        update["sampled_batch_width"] = width
    return dataclasses.replace(plan, spec=plan.spec.model_copy(update=update)) if update else plan


def builts_of(plan, cell: int, n: int):
    from phalanx.scenario._build import build
    from phalanx.sweep._spec import scenario_from

    first = cell * plan.spec.samples
    return [
        build(scenario_from(plan.base_toml, plan.overrides(first + k), f"run {first + k}"))
        for k in range(n)
    ]


def batch(builts, width: int) -> None:
    from phalanx.sim._sampled_batch import simulate_sampled_batch

    b = builts[0]
    for k in range(0, len(builts), width):
        part = builts[k : k + width]
        simulate_sampled_batch(
            [x.loop for x in part], [x.hardware for x in part], [x.y0 for x in part],
            b.t_final, b.sample_rate, b.sampled, [x.guards for x in part], width=width,
        )  # fmt: skip


def seconds_per_run(builts, width: int) -> float:
    t = time.perf_counter()
    batch(builts, width)
    return (time.perf_counter() - t) / len(builts)


def in_process(args) -> None:
    plan = plan_of(args.horizon)
    widths = [int(w) for w in args.widths.split(",") if w]
    most = max(widths)
    builts = builts_of(plan, args.cell, 2 * most)
    t = time.perf_counter()
    batch(builts[:1], 1)
    print(f"paper-mc cell {args.cell} ({plan.cell_label(args.cell)}), {args.horizon:g} s at 100 Hz;"
          f" width 1 first call (compile) {time.perf_counter() - t:.1f} s", flush=True)  # fmt: skip
    for w in widths:
        if w > 1:
            t = time.perf_counter()
            batch(builts[:w], w)  # compile
            compile_s = time.perf_counter() - t
        ref = seconds_per_run(builts[:2], 1)
        per_run = seconds_per_run(builts[most - w : most + w] if w > 1 else builts[:4], w)
        note = f"; first batch incl. compile {compile_s:.1f} s" if w > 1 else ""
        print(f"width {w:3d}: {1 / per_run:6.2f} runs/s ({per_run:.3f} s/run), width-1 reference"
              f" {ref:.3f} s/run: {ref / per_run:.2f}x{note}", flush=True)  # fmt: skip


def sweep_seconds(plan, workers: int) -> tuple[float, int]:
    from phalanx.sweep._runner import run_sweep

    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        report = run_sweep(plan, Path(tmp) / "store", workers=workers)
        return time.perf_counter() - t, report.failed


def on_dask(args) -> None:
    workers = [int(p) for p in args.workers.split(",") if p]
    for p in workers:
        for w in [int(x) for x in args.dask_widths.split(",") if x]:
            plan = plan_of(None, samples=args.dask_runs, width=w)
            dt, failed = sweep_seconds(plan, p)
            print(f"dask {p} x width {w:3d}: {plan.n_runs / dt:6.2f} runs/s ({plan.n_runs} runs of"
                  f" 80 s, {failed} failed, {dt:.1f} s incl. start-up)", flush=True)  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--horizon", type=float, default=80.0)
    ap.add_argument("--widths", default="1,4,10,16")
    ap.add_argument("--cell", type=int, default=0)
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--dask-widths", default="1,10")
    ap.add_argument("--dask-runs", type=int, default=20, help="draws per cell (x 4 cells)")
    ap.add_argument("--full", action="store_true", help="also the 1,000 draws on 2 workers")
    args = ap.parse_args()
    if args.widths:
        in_process(args)
    if args.workers:
        on_dask(args)
    if args.full:
        plan = plan_of(None)
        dt, failed = sweep_seconds(plan, 2)
        print(f"paper-mc, 1000 draws at 100 Hz, 2 workers, sampled_batch_width "
              f"{plan.sampled_width}: {dt:.1f} s wall ({failed} failed); target <= 120 s: "
              f"{'met' if dt <= 120 else 'NOT met'}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
