"""Scenario (validated, typed) -> the engine's objects: ClosedLoop, initial state, settings.

This is the only place that knows both the file format and the engine; nothing downstream reads
a scenario file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ..disturbances import WHEELS, Disturbances, WheelDisturbance
from ..formation.reference import FormationReference
from ..network.attacks import FIELDS, LinkAttack, NetworkAttacks
from ..robots.dynamics import RobotParams
from ..robots.leader import VelocityProfile
from ..signals import Constant, Pulses, Signal, SignalSum, Sinusoid
from ..sim.closed_loop import ClosedLoop, ControllerGroup, FleetState, initial_fleet_state
from ..sim.simulate import Guards, SolverSettings
from .schema import RobotParamsSpec, Scenario


@dataclass(frozen=True)
class BuiltScenario:
    """Everything needed to simulate, derived from a Scenario."""

    scenario: Scenario
    loop: ClosedLoop
    y0: FleetState
    robot_ids: tuple[int, ...]  # robot id of each internal index
    t_final: float
    sample_rate: float
    settings: SolverSettings
    guards: Guards

    @property
    def follower_ids(self) -> tuple[int, ...]:
        return tuple(self.robot_ids[k] for k in self.loop.followers)


def build_signal(spec) -> Signal:
    window = dict(start=spec.start, end=spec.end)
    if spec.kind == "constant":
        return Constant(spec.value, **window)
    if spec.kind in ("sine", "cosine"):
        phase = spec.phase + (math.pi / 2 if spec.kind == "cosine" else 0.0)
        return Sinusoid(spec.amplitude, spec.hz, phase=phase, offset=spec.offset, **window)
    if spec.kind == "pulses":
        return Pulses(spec.times, spec.values, spec.width, **window)
    raise ValueError(f"unknown signal kind {spec.kind!r}")


def _robot_params(scn: Scenario, robot) -> RobotParamsSpec:
    overrides = {k: v for k, v in robot.params.model_dump().items() if v is not None}
    return scn.robot_params.model_copy(update=overrides)


def build(scn: Scenario) -> BuiltScenario:
    ids = tuple(r.id for r in scn.robots)
    index = {rid: k for k, rid in enumerate(ids)}
    parent = scn.parent_of()
    root = index[scn.leader.robot]
    followers = tuple(k for k, rid in enumerate(ids) if rid in parent)
    slot = {ids[k]: s for s, k in enumerate(followers)}  # robot id -> follower slot
    leaders = tuple(index[parent[ids[k]]] for k in followers)
    edges = {e.follower: e for e in scn.formation.edges}
    follower_robots = [scn.robots[k] for k in followers]

    def stack(values) -> jnp.ndarray:
        return jnp.asarray(np.asarray(values, dtype=np.float64))

    params = [_robot_params(scn, r) for r in follower_robots]
    robots = RobotParams(
        **{k: stack([getattr(p, k) for p in params]) for k in RobotParams.__annotations__}
    )
    groups: dict[tuple, list[int]] = {}  # group key -> follower slots
    specs = [scn.controller_for(r.id) for r in follower_robots]
    for slot_k, spec in enumerate(specs):
        groups.setdefault(spec.group_key(), []).append(slot_k)
    controllers = tuple(
        ControllerGroup(
            slots=tuple(slots), controller=type(specs[slots[0]]).build([specs[k] for k in slots])
        )
        for slots in groups.values()
    )

    def edge_value(rid: int, key: str) -> float:
        v = getattr(edges[rid], key)
        return getattr(scn.formation, key) if v is None else v

    reference = FormationReference(
        l_d=stack([edge_value(ids[k], "l_d") for k in followers]),
        psi_d=stack([edge_value(ids[k], "psi_d") for k in followers]),
    )
    sensor_offset = stack([edge_value(ids[k], "sensor_offset") for k in followers])
    motion = VelocityProfile(
        v=SignalSum(tuple(build_signal(s) for s in scn.leader.v)),
        omega=SignalSum(tuple(build_signal(s) for s in scn.leader.omega)),
    )
    attack_entries = []
    for a in scn.attacks:
        receivers = (
            [a.receiver]
            if a.receiver is not None
            else [f for f, lead in parent.items() if lead == a.transmitter]
        )
        for rid in sorted(receivers):
            attack_entries.append(
                LinkAttack(slot[rid], FIELDS.index(a.field), build_signal(a.signal))
            )
    attacks = NetworkAttacks(tuple(attack_entries), len(followers))
    dist_entries = []
    for dspec in scn.disturbances:
        targets = dspec.robots if dspec.robots is not None else [ids[k] for k in followers]
        for rid in targets:
            dist_entries.append(
                WheelDisturbance(slot[rid], WHEELS.index(dspec.wheel), build_signal(dspec.signal))
            )
    disturbances = Disturbances(tuple(dist_entries), len(followers))

    loop = ClosedLoop(
        root=root,
        followers=followers,
        leaders=leaders,
        robots=robots,
        sensor_offset=sensor_offset,
        reference=reference,
        leader_motion=motion,
        attacks=attacks,
        disturbances=disturbances,
        controllers=controllers,
    )
    y0 = initial_fleet_state(
        loop,
        leader_pose=stack(scn.robots[root].pose),
        poses=stack([r.pose for r in follower_robots]),
        velocities=stack([r.velocity for r in follower_robots]),
    )
    sim = scn.sim
    return BuiltScenario(
        scenario=scn,
        loop=loop,
        y0=jax.block_until_ready(y0),
        robot_ids=ids,
        t_final=sim.t_final,
        sample_rate=sim.sample_rate,
        settings=SolverSettings(
            method=sim.solver, rtol=sim.rtol, atol=sim.atol, dt=sim.dt, max_steps=sim.max_steps
        ),
        guards=Guards(
            min_distance=sim.min_distance, max_speed=sim.max_speed, max_position=sim.max_position
        ),
    )
