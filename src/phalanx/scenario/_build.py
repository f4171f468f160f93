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

from .._disturbances import WHEELS, Disturbances, WheelDisturbance
from .._signals import (
    Constant,
    MultiSine,
    Pulses,
    PulseTrain,
    Ramp,
    Signal,
    SignalSum,
    Sinusoid,
    SmoothStep,
)
from ..formation._reference import FormationReference, ReferenceChange
from ..network._attacks import FIELDS, LinkAttack, NetworkAttacks
from ..robots._dynamics import RobotParams
from ..robots._leader import VelocityProfile
from ..sim._closed_loop import ClosedLoop, ControllerGroup, FleetState, initial_fleet_state
from ..sim._simulate import Guards, SolverSettings
from ._load import resolve
from ._schema import RobotParamsSpec, Scenario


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


def build_signal(spec, t_final: float) -> Signal:
    """The engine signal of a resolved signal spec (no `random`: see load.resolve). `t_final`
    bounds an endless pulse train, whose edges must be listed as discontinuities."""
    window = dict(start=spec.start, end=spec.end)
    if spec.kind in ("constant", "step"):
        return Constant(spec.value, **window)
    if spec.kind == "ramp":
        return Ramp(spec.slope, **window)
    if spec.kind in ("sine", "cosine"):
        phase = spec.phase + (math.pi / 2 if spec.kind == "cosine" else 0.0)
        return Sinusoid(spec.amplitude, spec.hz, phase=phase, offset=spec.offset, **window)
    if spec.kind == "pulses":
        return Pulses(spec.times, spec.values, spec.width, **window)
    if spec.kind == "pulse_train":
        # identical on [0, t_final]: the train is cut one period after the run ends
        end = min(spec.end, t_final + spec.period)
        return PulseTrain(spec.amplitude, spec.period, spec.width, spec.start, end)
    if spec.kind == "multisine":
        return MultiSine(spec.amplitudes, spec.frequencies, spec.phases, **window)
    raise ValueError(f"signal kind {spec.kind!r} must be resolved before build")


def reference_parts(value) -> tuple[float, list[SmoothStep]]:
    """A reference of the file (a number, a transition or a list of them) as the engine's
    constant plus smooth steps: value(t) = from_0 + sum_k (to_k - from_k) smoothstep_k(t), which
    is the chained transitions because each starts where the previous one ended."""
    if isinstance(value, float | int):
        return float(value), []
    chain = value if isinstance(value, list) else [value]
    steps = [SmoothStep(tr.to - tr.from_, tr.start, tr.end) for tr in chain]
    return chain[0].from_, steps


def _robot_params(scn: Scenario, robot) -> RobotParamsSpec:
    overrides = {k: v for k, v in robot.params.model_dump().items() if v is not None}
    return scn.robot_params.model_copy(update=overrides)


def build(scn: Scenario) -> BuiltScenario:
    """The engine objects of `resolve(scn)`: BuiltScenario.scenario is the resolved scenario."""
    scn = resolve(scn)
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

    def edge_value(rid: int, key: str):
        v = getattr(edges[rid], key)
        return getattr(scn.formation, key) if v is None else v

    constants: dict[str, list[float]] = {"l_d": [], "psi_d": []}
    changes = []
    for slot_k, k in enumerate(followers):
        for quantity, key in enumerate(("l_d", "psi_d")):
            constant, steps = reference_parts(edge_value(ids[k], key))
            constants[key].append(constant)
            changes += [ReferenceChange(slot_k, quantity, step) for step in steps]
    reference = FormationReference(
        l_d=stack(constants["l_d"]), psi_d=stack(constants["psi_d"]), changes=tuple(changes)
    )
    sensor_offset = stack([edge_value(ids[k], "sensor_offset") for k in followers])
    t_final = scn.sim.t_final
    motion = VelocityProfile(
        v=SignalSum(tuple(build_signal(s, t_final) for s in scn.leader.v)),
        omega=SignalSum(tuple(build_signal(s, t_final) for s in scn.leader.omega)),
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
                LinkAttack(slot[rid], FIELDS.index(a.field), build_signal(a.signal, t_final))
            )
    attacks = NetworkAttacks(tuple(attack_entries), len(followers))
    dist_entries = []
    for dspec in scn.disturbances:
        targets = dspec.robots if dspec.robots is not None else [ids[k] for k in followers]
        for rid in targets:
            dist_entries.append(
                WheelDisturbance(
                    slot[rid], WHEELS.index(dspec.wheel), build_signal(dspec.signal, t_final)
                )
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
