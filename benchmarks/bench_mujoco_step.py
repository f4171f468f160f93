"""The MuJoCo body alone (no controller, no JAX in the loop): microseconds per
`MujocoWorld.step` call, one 10 ms control interval of G robots, for one fleet model against G
single-robot models, and for each integrator; with the disturbance held over the interval
(one `mj_step(nstep=n)`) and varying per substep (a Python loop over the substeps).

    python benchmarks/bench_mujoco_step.py [--robots 4] [--calls 300] [--repeats 5]

The robots drive the paper's robot with torques of 30 +- 20 N m (random per call, seeded), on
friction 5, 1, 0.3, 0.05 in turn: gripping and slipping wheels. Run on demand (not part of
the tests); numbers go to docs/mujoco.md. Best of `repeats`: the machine is shared.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from phalanx.plants._mujoco import INTEGRATORS, MujocoState, MujocoUnicycle
from phalanx.robots._dynamics import paper_robot_params

jax.config.update("jax_enable_x64", True)

DT = 0.01


def fleet_plant(g: int, integrator: str) -> MujocoUnicycle:
    p = paper_robot_params()
    params = jax.tree.map(lambda x: jnp.stack([x * (1 + 0.05 * k) for k in range(g)]), p)
    friction = jnp.array([(5.0, 1.0, 0.3, 0.05)[k % 4] for k in range(g)])
    return MujocoUnicycle(params=params, friction=friction, integrator=integrator)


def split(plant: MujocoUnicycle) -> list[MujocoUnicycle]:
    g = plant.friction.shape[0]
    return [jax.tree.map(lambda x, k=k: x[k : k + 1], plant) for k in range(g)]


def start(plant: MujocoUnicycle) -> MujocoState:
    g = plant.friction.shape[0]
    poses = jnp.array([[3.0 * k, 0.0, 0.1 * k] for k in range(g)])
    s = plant.initial_state(poses, jnp.tile(jnp.array([1.0, 0.2]), (g, 1)))
    return MujocoState(np.asarray(s.qpos), np.asarray(s.qvel))


def per_call(step, state, commands, disturbances, repeats: int) -> float:
    """Best of `repeats` mean seconds per call over the command sequence."""
    best = float("inf")
    for _ in range(repeats):
        s = state
        t0 = time.perf_counter()
        for c in commands:
            s = step(s, c, disturbances, DT)
        best = min(best, (time.perf_counter() - t0) / len(commands))
    return best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--robots", type=int, default=4)
    p.add_argument("--calls", type=int, default=300)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    g = args.robots
    commands = 30.0 + 20.0 * np.random.default_rng(0).normal(size=(args.calls, g, 2))
    print(f"us per step call: {g} robots, {DT * 1e3:g} ms interval, 1 ms physics step")
    print(f"{'integrator':<13}{'fleet held':>12}{'fleet varying':>15}{'per-robot held':>16}")
    for integrator in INTEGRATORS:
        plant = fleet_plant(g, integrator)
        world = plant.host_world()
        n = world.substeps(DT)
        held = np.full((n, g, 2), 0.5)
        varying = np.random.default_rng(1).normal(size=(n, g, 2))
        state = start(plant)
        fleet_held = per_call(world.step, state, commands, held, args.repeats)
        fleet_varying = per_call(world.step, state, commands, varying, args.repeats)

        singles = split(plant)
        worlds = [s.host_world() for s in singles]
        states = [start(s) for s in singles]

        def step_each(states, command, dist, dt, worlds=worlds):
            return [
                w.step(s, command[k : k + 1], dist[:, k : k + 1], dt)
                for k, (w, s) in enumerate(zip(worlds, states, strict=True))
            ]

        singles_held = per_call(step_each, states, commands, held, args.repeats)
        print(
            f"{integrator:<13}{fleet_held * 1e6:>12.0f}{fleet_varying * 1e6:>15.0f}"
            f"{singles_held * 1e6:>16.0f}"
        )


if __name__ == "__main__":
    main()
