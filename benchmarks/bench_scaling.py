"""Cost vs fleet size: one leader and N followers in a two-level tree, N = 4, 16, 64, 256, 1024.

    python benchmarks/bench_scaling.py [--sizes 4,16,64,256,1024] [--t-final 2]

The tree scenario is generated as a dict (robots, formation.edges, ...) and validated by
phalanx.scenario.validate_scenario. The root leader has B = ceil(sqrt(N)) followers; every other
follower follows one of them (round robin), so the depth is 2 whatever N (a binary tree of 64
followers is 6 levels deep and diverged: a deep chain tests the formation, not the engine).
Siblings fan out over psi_d in [-pi/3, pi/3] at l_d = 3 m
(level 1) or 3 + 1.5 (rank mod 3) m (level 2), and start at their desired places, at rest. Every
follower runs the paper's secure controller (729 RBF nodes: 1,470 states per follower).
Reported: compile time and wall time per simulated second (excluding compilation), so < 1 means
faster than real time, and the cost per step and follower (constant = linear in N).
Numbers: README.md and docs/sweeps.md.
"""

from __future__ import annotations

import argparse
import math
import time

from phalanx._config import set_process_defaults

set_process_defaults()  # the XLA flags and EQX_ON_ERROR of the phalanx command

import jax

jax.config.update("jax_enable_x64", True)  # the engine's float64, for the internals used here

import phalanx  # noqa: F401


def tree_scenario(n_followers: int, t_final: float) -> dict:
    branching = max(1, math.ceil(math.sqrt(n_followers)))
    leader_of = {k: 0 if k <= branching else 1 + (k - branching - 1) % branching
                 for k in range(1, n_followers + 1)}  # fmt: skip
    children: dict[int, list[int]] = {}
    for k, lead in leader_of.items():
        children.setdefault(lead, []).append(k)
    poses = {0: (0.0, 0.0, math.pi / 2)}
    robots = [{"id": 0, "pose": [0.0, 0.0, math.pi / 2]}]
    edges = []
    for k in range(1, n_followers + 1):  # leaders come before their followers
        lead = leader_of[k]
        siblings = children[lead]
        rank = siblings.index(k)
        psi_d = (
            0.0
            if len(siblings) == 1
            else -math.pi / 3 + 2 * math.pi / 3 * rank / (len(siblings) - 1)
        )
        l_d = 3.0 if lead == 0 else 3.0 + 1.5 * (rank % 3)
        lx, ly, lth = poses[lead]
        # behind the leader (heading pi/2 at t = 0), spread sideways by psi_d
        x, y = lx + l_d * math.sin(psi_d), ly - l_d * math.cos(psi_d)
        poses[k] = (x, y, lth)
        robots.append({"id": k, "pose": [x, y, lth]})
        edges.append({"leader": lead, "follower": k, "l_d": l_d, "psi_d": psi_d})
    return {
        "name": f"tree-{n_followers}",
        "sim": {"t_final": t_final, "sample_rate": 10.0},
        "robots": robots,
        "leader": {"robot": 0, "v": [{"kind": "constant", "value": 0.5}]},
        "formation": {"l_d": 3.0, "sensor_offset": 0.3, "edges": edges},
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
    from phalanx.scenario._build import build
    from phalanx.scenario._load import validate_scenario
    from phalanx.sim._simulate import integrate

    print(f"two-level tree, t_final = {args.t_final} s, tsit5 rtol 1e-6 atol 1e-8, 10 Hz output")
    for n in [int(s) for s in args.sizes.split(",") if s]:
        scn = validate_scenario(tree_scenario(n, args.t_final), f"tree-{n}")
        b = build(scn)
        run = (b.loop, b.y0, b.t_final, b.sample_rate, b.settings, b.guards)
        t = time.perf_counter()
        integrate(*run)
        first = time.perf_counter() - t
        t = time.perf_counter()
        traj = integrate(*run)
        dt = time.perf_counter() - t
        status = "ok" if traj.failure is None else traj.failure.message(b.robot_ids)
        print(
            f"N = {n:5d}: {dt / args.t_final:8.3f} s per simulated s "
            f"({traj.num_steps} steps, {1e3 * dt / max(traj.num_steps, 1):.2f} ms/step, "
            f"{1e6 * dt / max(traj.num_steps, 1) / n:.0f} us/step/follower; "
            f"first call incl. compile {first:.1f} s; {status})",
            flush=True,
        )


if __name__ == "__main__":
    main()
