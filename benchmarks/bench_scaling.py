"""Cost vs fleet size: one leader and N followers in a binary tree, N = 4, 16, 64, 256, 1024.

    python benchmarks/bench_scaling.py [--sizes 4,16,64,256,1024] [--t-final 2]

The tree scenario is generated as a TOML-like dict (robots, formation.edges, ...) and validated by
phalanx.scenario.validate_scenario: follower k follows robot (k - 1) // 2, psi_d alternates
+-pi/4, children are placed behind their leader at the desired distance. Reported: compile time
and wall time per simulated second (excluding compilation), so < 1 means faster than real time.
Numbers: docs/sweeps.md.
"""

from __future__ import annotations

import argparse
import math
import os
import time

os.environ.setdefault(
    "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
)

import phalanx  # noqa: F401


def tree_scenario(n_followers: int, t_final: float) -> dict:
    l_d = 3.0
    poses = {0: (0.0, 0.0, math.pi / 2)}
    robots = [{"id": 0, "pose": [0.0, 0.0, math.pi / 2]}]
    edges = []
    for k in range(1, n_followers + 1):
        lead = (k - 1) // 2
        psi_d = math.pi / 4 if k % 2 else -math.pi / 4
        lx, ly, lth = poses[lead]
        # behind the leader (its heading pi/2 at t = 0), spread sideways by psi_d
        x = lx + l_d * math.sin(psi_d) * (1.0 + 0.2 * (lead > 0))
        y = ly - l_d * math.cos(psi_d)
        poses[k] = (x, y, lth)
        robots.append({"id": k, "pose": [x, y, lth]})
        edges.append({"leader": lead, "follower": k, "psi_d": psi_d})
    return {
        "name": f"tree-{n_followers}",
        "sim": {"t_final": t_final, "sample_rate": 10.0},
        "robots": robots,
        "leader": {"robot": 0, "v": [{"kind": "constant", "value": 0.5}]},
        "formation": {"l_d": l_d, "sensor_offset": 0.3, "edges": edges},
        "attacks": [
            {
                "transmitter": 0,
                "field": "v",
                "signal": {"kind": "sine", "amplitude": 1.0, "frequency": 0.1},
            },
        ],
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="4,16,64,256,1024")
    ap.add_argument("--t-final", type=float, default=2.0)
    args = ap.parse_args()
    from phalanx.scenario import build, validate_scenario
    from phalanx.sim.simulate import simulate

    print(f"binary tree, t_final = {args.t_final} s, tsit5 rtol 1e-6 atol 1e-8, 10 Hz output")
    for n in [int(s) for s in args.sizes.split(",") if s]:
        scn = validate_scenario(tree_scenario(n, args.t_final), f"tree-{n}")
        b = build(scn)
        run = (b.loop, b.y0, b.t_final, b.sample_rate, b.settings, b.guards)
        t = time.perf_counter()
        simulate(*run)
        first = time.perf_counter() - t
        t = time.perf_counter()
        traj = simulate(*run)
        dt = time.perf_counter() - t
        status = "ok" if traj.failure is None else traj.failure.message(b.robot_ids)
        print(
            f"N = {n:5d}: {dt / args.t_final:8.3f} s per simulated s "
            f"({traj.num_steps} steps, {1e3 * dt / max(traj.num_steps, 1):.2f} ms/step; "
            f"first call incl. compile {first:.1f} s; {status})",
            flush=True,
        )


if __name__ == "__main__":
    main()
