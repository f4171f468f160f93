"""Scenario (validated, typed) -> the engine's objects: ClosedLoop, initial state, settings.

This is the only place that knows both the file format and the engine; nothing downstream reads
a scenario file.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .. import _registry
from .._disturbances import WHEELS, Disturbances, WheelDisturbance
from .._signals import Signal, SignalSum, SmoothStep
from ..formation._reference import FormationReference, ReferenceChange
from ..network._attacks import FIELDS, LinkAttack, NetworkAttacks
from ..robots._dynamics import RobotParams
from ..robots._leader import VelocityProfile
from ..sim._closed_loop import ClosedLoop, ControllerGroup, FleetState, initial_fleet_state
from ..sim._simulate import Guards, SolverSettings
from ._kinds import SignalTable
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


def build_signal(spec: SignalTable, t_final: float) -> Signal:
    """The engine signal of a resolved signal table (no `random`: see _load.resolve), built by
    its registered kind. `t_final` bounds what must be finite on [0, t_final] (the edges of an
    endless pulse train, each a discontinuity)."""
    kind = _registry.signals.get(spec.kind)
    assert kind is not None, spec.kind  # validated tables name registered kinds
    return kind.build(spec, t_final)


def structure_of(tree) -> tuple:
    """What must be equal for two engine objects to be stacked and vmapped together: the class,
    the pytree layout with its static fields, and every leaf's shape and dtype."""
    leaves, treedef = jax.tree.flatten(tree)
    return (
        type(tree),
        treedef,
        tuple((np.shape(x), np.asarray(x).dtype.str) for x in leaves),
    )


def stack_by_structure(items: list) -> list[tuple[tuple[int, ...], object]]:
    """(positions, stacked object) per structure, in order of first appearance: the objects of
    one structure stacked along a new leading axis of their leaves (float64 arrays)."""
    groups: dict[tuple, list[int]] = {}
    for k, item in enumerate(items):
        groups.setdefault(structure_of(item), []).append(k)
    return [
        (
            tuple(slots),
            jax.tree.map(
                lambda *xs: jnp.asarray(np.stack([np.asarray(x) for x in xs])),
                *[items[k] for k in slots],
            ),
        )
        for slots in groups.values()
    ]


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


def _controller(spec):
    """One follower's engine controller, built by its registered kind."""
    kind = _registry.controllers.get(spec.kind)
    assert kind is not None, spec.kind  # validated tables name registered kinds
    return kind.build(spec)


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
    controllers = tuple(
        ControllerGroup(slots=slots, controller=stacked)
        for slots, stacked in stack_by_structure(
            [_controller(scn.controller_for(r.id)) for r in follower_robots]
        )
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
