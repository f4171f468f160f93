"""Write the bundled scenario tree-20-obstacles: tree-20 with every follower started at its
desired place, sampled at 100 Hz for 20 s and unattacked, among 30 seeded random discs off the
leader's path.

    python examples/obstacle_field.py > src/phalanx/scenario/bundled/tree-20-obstacles.toml

The discs have radius U(0.2, 0.5) m and lie uniform over x in [4, 30] m, y in [-18, 30] m
(where the formation drives in 60 s). Each is at least 1 m from every other disc, 2 m from
every robot's start and 2 m from the root leader's path: the root follows its prescribed
motion and is not filtered, so a disc on its way would be hit whatever the followers do. The
seed is numpy's default_rng(2026).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

import phalanx as px

SEED, COUNT = 2026, 30
RATE = 100.0  # [Hz] sampled-data control: the benchmark's filtered run
HORIZON = 20.0  # [s] the filtered run diverges at 24.8 s, as the leader turns (findings §10)
HEADER = """\
# tree-20 among 30 seeded random obstacles, with the safety filter on every follower: the
# paper's leader profile, discs of radius 0.2-0.5 m off the root leader's path, every follower
# at rest at its desired place at t = 0 (tree-20 starts them 0.5 m off it), sampled-data
# control at 100 Hz, 20 s. No attacks: tree-20 under the paper's attacks at 100 Hz diverges at
# 5.1 s even without obstacles or a filter; and with the filter this run diverges at 24.8 s,
# when the leader turns (docs/findings.md §10). Every body is a disc of its half track width
# R = 0.75 m. Written by `python
# examples/obstacle_field.py` (numpy seed 2026): edit that, not this file.
# `phalanx run tree-20-obstacles --set safety=null` drives the same formation without the filter.
"""


def desired_poses(scn) -> dict[int, list[float]]:
    """Every robot at its desired place (eq. 1 with l = l_d, psi = psi_d at t = 0), heading 0."""
    d0, l0, psi0 = scn.formation.sensor_offset, scn.formation.l_d, scn.formation.psi_d
    parent = {e.follower: e for e in scn.formation.edges}
    poses = {scn.leader.robot: list(next(r.pose for r in scn.robots if r.id == scn.leader.robot))}

    def place(rid):
        if rid in poses:
            return poses[rid]
        e = parent[rid]
        x, y, _ = place(e.leader)
        l_d = e.l_d if isinstance(e.l_d, float) else l0
        psi_d = e.psi_d if isinstance(e.psi_d, float) else psi0
        d = e.sensor_offset if e.sensor_offset is not None else d0
        poses[rid] = [round(x - l_d * math.cos(psi_d) - d, 3), round(y + l_d * math.sin(psi_d), 3),
                      0.0]  # fmt: skip
        return poses[rid]

    for r in scn.robots:
        place(r.id)
    return poses


def root_path(scn, dt: float = 0.05) -> np.ndarray:
    """(n, 2) the root leader's path under its prescribed (v, omega)."""
    loop = px.build(scn).loop
    x, y, th = scn.robots[0].pose
    times = np.arange(0.0, scn.sim.t_final, dt)
    with jax.enable_x64(True):  # phalanx's numbers are float64; this script calls JAX itself
        profile = np.asarray(jax.vmap(loop.leader_motion)(jnp.asarray(times)))
    out = []
    for v, w in profile:
        x, y, th = x + dt * v * math.cos(th), y + dt * v * math.sin(th), th + dt * w
        out.append((x, y))
    return np.asarray(out)


def field(scn, starts: np.ndarray, seed: int = SEED, count: int = COUNT) -> list:
    path = root_path(scn)
    rng = np.random.default_rng(seed)
    discs: list[tuple[float, float, float]] = []
    while len(discs) < count:
        x, y, r = rng.uniform(4, 30), rng.uniform(-18, 30), rng.uniform(0.2, 0.5)
        if np.min(np.hypot(*(starts - [x, y]).T)) < 2.0 + r:
            continue
        if np.min(np.hypot(*(path - [x, y]).T)) < 2.0 + r:
            continue
        if any(np.hypot(x - a, y - b) < 1.0 + r + c for a, b, c in discs):
            continue
        discs.append((round(x, 3), round(y, 3), round(r, 3)))
    return discs


def main() -> None:
    from importlib.resources import files

    scn = px.load_scenario("tree-20").replace({"sim.control_rate": RATE, "sim.t_final": HORIZON})
    poses = desired_poses(scn)
    text = files("phalanx.scenario").joinpath("bundled/tree-20.toml").read_text()
    body = text[text.index('name = "tree-20"') :]
    body = body.replace('name = "tree-20"', 'name = "tree-20-obstacles"', 1)
    body = body.replace(
        "t_final = 60.0          # [s]",
        f"t_final = {HORIZON}          # [s]\ncontrol_rate = {RATE}    # [Hz]",
        1,
    )
    body = body[: body.index("[[attacks]]")].rstrip() + "\n"  # no attacks: see HEADER
    lines = body.splitlines()
    for k, line in enumerate(lines):
        if line.startswith("description = "):
            lines[k] = ('description = "tree-20 among 30 seeded random obstacles, safety filter on '
                        'every follower"')  # fmt: skip
    out, rid = [], None
    for line in lines:
        if line.startswith("id = "):
            rid = int(line.split("=")[1].split("#")[0])
        if line.startswith("pose = ") and rid is not None and rid != scn.leader.robot:
            line = f"pose = {poses[rid]}"
        out.append(line)
    starts = np.array([p[:2] for p in poses.values()])
    print(HEADER + "\n".join(out))
    print("\n[safety]                # high-order barriers at the point ahead (d_j = 0.3 m)")
    print('kind = "barrier"\n')
    for x, y, r in field(scn, starts):
        print(f'[[obstacles]]\nkind = "circle"\ncenter = [{x}, {y}]\nradius = {r}\n')


if __name__ == "__main__":
    main()
