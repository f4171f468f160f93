"""The fleet's speed (issue 27's targets): one OS process per robot on loopback.

    python benchmarks/bench_fleet.py [--t-final 80] [--skip-realtime]

- lockstep: the fleet's run of paper-sine at 100 Hz against the in-process sampled run of the
  same scenario (without attacks) in this process, after its compilation. Target: at most 5x.
  The floor: each event needs every follower's compiled call, timed alone here; on C cores
  the stepping takes at least followers x call / C per event.
  The fleet's wall time is split into its start (processes, imports, builds, compilation from
  the persistent cache) and its stepping (the first event to the last).
- realtime: 5 robots at 100 Hz on the wall clock. Targets: one-way latency p99 at most 1 ms,
  no deadline missed. CPU seconds per robot process.
Both with keys (HMAC-SHA256). Run it on a quiet machine: every process competes for the cores.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--t-final", type=float, default=80.0)
    parser.add_argument("--skip-realtime", action="store_true")
    args = parser.parse_args()
    import phalanx as px

    px.enable_compilation_cache()
    scn = px.load_scenario(
        "paper-sine", set={"sim.t_final": args.t_final, "sim.control_rate": 100.0}
    )
    clean = scn.model_copy(update={"attacks": []})
    built = px.build(clean)
    px.simulate(built)  # compiled
    t = time.perf_counter()
    px.simulate(built)
    in_process = time.perf_counter() - t
    floor = _follower_call(built)
    keys = os.path.join(tempfile.mkdtemp(), "keys")
    px.write_keys(keys, [(e.leader, e.follower) for e in scn.formation.edges])
    px.run_fleet(
        px.load_scenario("paper-sine", set={"sim.t_final": 0.05, "sim.control_rate": 100.0}),
        keys=keys,
    )  # fmt: skip  (the robots' programs into the persistent cache)
    t = time.perf_counter()
    ds = px.run_fleet(clean, keys=keys)
    wall = time.perf_counter() - t
    step = ds.attrs["fleet_stepping_seconds"]
    n_events = ds.sizes["time"]
    print(f"paper-sine, {args.t_final:g} s at 100 Hz, 5 robots, keys on; {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.1f}")  # fmt: skip
    print("lockstep                                   [s]      ratio")
    print(f"  in-process sampled run (compiled)      {in_process:7.3f}")
    print(f"  fleet, whole command                   {wall:7.3f}   {wall / in_process:7.1f}x")
    print(f"  fleet, start (processes, builds)       {ds.attrs['fleet_startup_seconds']:7.3f}")
    print(f"  fleet, stepping                        {step:7.3f}   {step / in_process:7.1f}x"
          f"   ({1e6 * step / n_events:.0f} us per event)")  # fmt: skip
    n_followers = sum(1 for r in clean.robots if r.id != clean.leader.robot)
    cores = os.cpu_count() or 1
    bound = n_followers * floor * n_events / min(cores, n_followers)
    print(f"  floor: one follower's compiled call    {floor * 1e6:7.0f} us alone, in this process;")
    print(f"         {n_followers} of them per event on {cores} cores   {bound:7.3f}   "
          f"{bound / in_process:7.1f}x   (the stepping cannot be faster)")  # fmt: skip
    if args.skip_realtime:
        return
    rt = px.run_fleet(clean, keys=keys, mode="realtime")
    fol = rt.where(rt.leader >= 0, drop=True)
    latency = fol.latency.values[np.isfinite(fol.latency.values)]
    print("realtime                                   ")
    print(f"  frames used                            {latency.size}")
    p50, p99 = np.percentile(latency, 50) * 1e6, np.percentile(latency, 99) * 1e6
    print(f"  latency p50 / p99 / max [us]           {p50:.0f} / {p99:.0f} / "
          f"{latency.max() * 1e6:.0f}   (target p99 <= 1000)")  # fmt: skip
    print(f"  periods without a fresh frame          {int(np.isnan(fol.latency.values).sum())}")
    print(
        f"  deadline misses (all robots)           {rt.attrs['fleet_deadline_misses']}   (target 0)"
    )
    print(f"  period start lateness p99 [us]         "
          f"{np.nanpercentile(rt.period_lateness.values, 99) * 1e6:.0f}")  # fmt: skip
    print(f"  compute per period p99 [us]            "
          f"{np.nanpercentile(rt.compute_time.values, 99) * 1e6:.0f}")  # fmt: skip
    print(f"  CPU [s] per process                    {rt.attrs['fleet_cpu_seconds']}")


def _follower_call(built, n: int = 2000) -> float:
    """[s] one follower's event (fleet/_robot.FollowerProgram, what its process calls each
    event) alone in this process: the fleet's floor per follower and event."""
    import jax
    import numpy as np

    from phalanx.fleet import _robot as R

    with jax.enable_x64(True):  # as a robot process runs (jax_enable_x64 set)
        part, state = R.follower_part(built, 0)
        program = R.FollowerProgram(part, state, built.guards)
    lead = R.Truth(np.zeros(3), np.array([0.5, 0.0]))
    data = np.array([0.0, 0.5, 0.0])
    for k in range(200):  # warm
        program.event(0.01 * k, 0.01, True, k, lead, True, data, 0.01 * k)
    t = time.perf_counter()
    for k in range(n):
        program.event(0.01 * k, 0.01, True, k, lead, True, data, 0.01 * k)
    return (time.perf_counter() - t) / n


if __name__ == "__main__":
    main()
