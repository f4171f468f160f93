"""Scenario (validated, typed) -> the engine's objects: ClosedLoop, initial state, settings.

This is the only place that knows both the file format and the engine; nothing downstream reads
a scenario file.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple, TypeVar

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .. import _registry
from .._disturbances import WHEELS, Disturbances, WheelDisturbance
from .._errors import Problem, ScenarioError
from .._signals import Signal, SignalSum, SmoothStep
from ..formation._reference import FormationReference, ReferenceChange
from ..network._attacks import FIELDS, LinkAttack, NetworkAttacks
from ..robots._leader import VelocityProfile
from ..sim import Hardware, SampledSettings, _cost
from ..sim._closed_loop import (
    ClosedLoop,
    ControllerGroup,
    FleetState,
    PlantGroup,
    initial_fleet_state,
)
from ..sim._simulate import Guards, SolverSettings, segment_splits
from ._hardware_build import actuators_of, hardware_of
from ._kinds import SignalTable
from ._load import resolve
from ._safety import safety_of
from ._schema import RobotParamsSpec, Scenario

_T = TypeVar("_T")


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
    hardware: Hardware | None = None  # sampled-data control (sim.control_rate); None: continuous
    sampled: SampledSettings | None = None
    initial_velocities: Array | None = None  # (N, 2) every robot's (v, omega) at t = 0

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


def stack_by_structure(items: list[_T]) -> list[tuple[tuple[int, ...], _T]]:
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


def _f64(values) -> jnp.ndarray:
    return jnp.asarray(np.asarray(values, dtype=np.float64))


class _Fleet(NamedTuple):
    """Who is who: robot ids, the root, the followers (in slot order) and their leaders."""

    ids: tuple[int, ...]  # robot id of each internal index
    root: int  # internal index of the root leader
    followers: tuple[int, ...]  # internal index of each follower slot
    leaders: tuple[int, ...]  # internal index of each follower's leader
    parent: dict[int, int]  # robot id -> its leader's robot id
    slot: dict[int, int]  # robot id -> follower slot


def _fleet(scn: Scenario) -> _Fleet:
    ids = tuple(r.id for r in scn.robots)
    index = {rid: k for k, rid in enumerate(ids)}
    parent = scn.parent_of()
    followers = tuple(k for k, rid in enumerate(ids) if rid in parent)
    return _Fleet(
        ids=ids,
        root=index[scn.leader.robot],
        followers=followers,
        leaders=tuple(index[parent[ids[k]]] for k in followers),
        parent=parent,
        slot={ids[k]: s for s, k in enumerate(followers)},
    )


def _plant_groups(scn: Scenario, robots: list) -> tuple[PlantGroup, ...]:
    """Each follower's body, built by its registered plant kind from its physical parameters;
    bodies of equal structure stacked into one group."""
    bodies = []
    for robot in robots:
        spec = scn.plant_for(robot.id)
        kind = _registry.plants.get(spec.kind)
        assert kind is not None, spec.kind  # validated tables name registered kinds
        bodies.append(kind.build(spec, _robot_params(scn, robot)))
    return tuple(PlantGroup(slots, plant) for slots, plant in stack_by_structure(bodies))


def _controller_groups(scn: Scenario, robots: list) -> tuple[ControllerGroup, ...]:
    """Each follower's controller, built by its registered kind; controllers of equal structure
    stacked into one group."""
    built = []
    for robot in robots:
        spec = scn.controller_for(robot.id)
        kind = _registry.controllers.get(spec.kind)
        assert kind is not None, spec.kind  # validated tables name registered kinds
        built.append(kind.build(spec))
    return tuple(
        ControllerGroup(slots, controller) for slots, controller in stack_by_structure(built)
    )


def _edge_value(scn: Scenario, rid: int, key: str):
    """A key of the edge into follower `rid`, or the formation-wide value."""
    v = getattr(next(e for e in scn.formation.edges if e.follower == rid), key)
    return getattr(scn.formation, key) if v is None else v


def _reference(scn: Scenario, fleet: _Fleet) -> FormationReference:
    """l_d, psi_d of every follower: constants plus the smooth transitions of the file."""
    constants: dict[str, list[float]] = {"l_d": [], "psi_d": []}
    changes = []
    for slot_k, k in enumerate(fleet.followers):
        for quantity, key in enumerate(("l_d", "psi_d")):
            constant, steps = reference_parts(_edge_value(scn, fleet.ids[k], key))
            constants[key].append(constant)
            changes += [ReferenceChange(slot_k, quantity, step) for step in steps]
    return FormationReference(
        l_d=_f64(constants["l_d"]), psi_d=_f64(constants["psi_d"]), changes=tuple(changes)
    )


def _leader_motion(scn: Scenario) -> VelocityProfile:
    t_final = scn.sim.t_final
    return VelocityProfile(
        v=SignalSum(tuple(build_signal(s, t_final) for s in scn.leader.v)),
        omega=SignalSum(tuple(build_signal(s, t_final) for s in scn.leader.omega)),
    )


def _attacks(scn: Scenario, fleet: _Fleet) -> NetworkAttacks:
    """Eq. (5) per link: an attack without a receiver is on every link of its transmitter."""
    entries = []
    for a in scn.attacks:
        if a.kind != "false-data":
            continue  # a packet attack (network/_channel.py)
        receivers = (
            [a.receiver]
            if a.receiver is not None
            else [f for f, lead in fleet.parent.items() if lead == a.transmitter]
        )
        for rid in sorted(receivers):
            signal = build_signal(a.signal, scn.sim.t_final)
            entries.append(LinkAttack(fleet.slot[rid], FIELDS.index(a.field), signal))
    return NetworkAttacks(tuple(entries), len(fleet.followers))


def _disturbances(scn: Scenario, fleet: _Fleet, plants: tuple[PlantGroup, ...]) -> Disturbances:
    """tau_d per wheel: a disturbance without `robots` acts on every follower with wheel
    torques (a velocity plant has none)."""
    torque = {s for g in plants if type(g.plant).input == "torque" for s in g.slots}
    entries = []
    for dspec in scn.disturbances:
        targets = (
            dspec.robots
            if dspec.robots is not None
            else [fleet.ids[k] for s, k in enumerate(fleet.followers) if s in torque]
        )
        for rid in targets:
            signal = build_signal(dspec.signal, scn.sim.t_final)
            entries.append(WheelDisturbance(fleet.slot[rid], WHEELS.index(dspec.wheel), signal))
    return Disturbances(tuple(entries), len(fleet.followers))


def build(scn: Scenario) -> BuiltScenario:
    """The engine objects of `resolve(scn)`: BuiltScenario.scenario is the resolved scenario.
    Raises ScenarioError if the run cannot finish on this machine (sim/_cost.py), naming the
    key that asks for too much and the estimate."""
    drawn = resolve(scn)
    built = _build(drawn)
    check_cost(built, scn)
    return built


def _build(scn: Scenario) -> BuiltScenario:
    """The engine objects of a resolved scenario."""
    fleet = _fleet(scn)
    robots = [scn.robots[k] for k in fleet.followers]
    plants = _plant_groups(scn, robots)
    offsets = [_edge_value(scn, fleet.ids[k], "sensor_offset") for k in fleet.followers]
    loop = ClosedLoop(
        root=fleet.root,
        followers=fleet.followers,
        leaders=fleet.leaders,
        plants=plants,
        sensor_offset=_f64(offsets),
        reference=_reference(scn, fleet),
        leader_motion=_leader_motion(scn),
        attacks=_attacks(scn, fleet),
        disturbances=_disturbances(scn, fleet, plants),
        controllers=_controller_groups(scn, robots),
        actuators=actuators_of(scn, [fleet.ids[k] for k in fleet.followers]),
        safety=safety_of(scn, fleet.ids, fleet.followers, fleet.parent, offsets),
    )
    velocities = _f64([r.velocity for r in robots])
    y0 = initial_fleet_state(
        loop,
        leader_pose=_f64(scn.robots[fleet.root].pose),
        poses=_f64([r.pose for r in robots]),
        velocities=velocities,
    )
    sim = scn.sim
    return BuiltScenario(
        scenario=scn,
        loop=loop,
        y0=jax.block_until_ready(y0),
        robot_ids=fleet.ids,
        t_final=sim.t_final,
        sample_rate=sim.sample_rate,
        settings=SolverSettings(
            method=sim.solver, rtol=sim.rtol, atol=sim.atol, dt=sim.dt, max_steps=sim.max_steps
        ),
        guards=Guards(
            min_distance=sim.min_distance, max_speed=sim.max_speed, max_position=sim.max_position
        ),
        hardware=hardware_of(scn, fleet.ids, fleet.followers, fleet.parent),
        sampled=None if sim.control_rate is None else SampledSettings(
            plant_step=sim.plant_step,
            plant_solver=sim.plant_solver, exact_filters=sim.controller_update == "exact-filter",
        ),
        initial_velocities=velocities,
    )  # fmt: skip


# ------------------------------------------------------------------------ what a run costs
def _signal_specs(scn: Scenario) -> Iterator[tuple[str, SignalTable]]:
    """(key path, spec) of every signal of the scenario."""
    for name in ("v", "omega"):
        for i, spec in enumerate(getattr(scn.leader, name)):
            yield f"leader.{name}[{i}]", spec
    for group in ("attacks", "disturbances"):
        for i, entry in enumerate(getattr(scn, group)):
            if getattr(entry, "kind", "false-data") == "false-data":
                yield f"{group}[{i}].signal", entry.signal


def _active_span(spec: SignalTable, t_final: float) -> float:
    return max(0.0, min(spec.end, t_final) - max(spec.start, 0.0))


def _oscillation(spec: SignalTable, given: SignalTable | None) -> tuple[str, float] | None:
    """(key suffix, highest frequency [Hz]) of a sinusoidal signal with a nonzero amplitude;
    a drawn `random` signal is named by its `cutoff`."""
    if given is not None and given.kind == "random":
        return ".cutoff", float(getattr(given, "cutoff", 0.0))
    if spec.kind in ("sine", "cosine") and getattr(spec, "amplitude", 0.0) != 0.0:
        key = ".frequency" if getattr(spec, "frequency", None) is not None else ".angular_frequency"
        return key, float(spec.hz)  # type: ignore[attr-defined]
    if spec.kind == "multisine":
        live = [f for f, a in zip(spec.frequencies, spec.amplitudes, strict=True) if a != 0.0]  # type: ignore[attr-defined]
        return ".frequencies", max(live, default=0.0)
    return None


def run_demand(built: BuiltScenario, given: Scenario | None = None) -> _cost.Demand:
    """What the built run asks for, with the key of each part (`given`: the scenario before
    its random signals were drawn, to name their keys)."""
    scn, t_final = built.scenario, built.t_final
    before = dict(_signal_specs(given)) if given is not None else {}
    jumps: list[tuple[str, float]] = []
    scales: list[_cost.TimeScale] = []
    for key, spec in _signal_specs(scn):
        count = build_signal(spec, t_final).num_discontinuities(t_final)
        jumps.append((f"{key}.period" if spec.kind == "pulse_train" else key, count))
        wave = _oscillation(spec, before.get(key))
        span = _active_span(spec, t_final)
        if wave is not None and wave[1] > 0.0 and span > 0.0:
            scales.append(
                _cost.TimeScale(key + wave[0], 0.5 / wave[1], span, f"a {wave[1]:g} Hz oscillation")
            )
    jumps.append(("formation", float(len(built.loop.reference.discontinuities()))))
    stability = _cost.STABILITY.get(scn.sim.solver, 4.0)
    for k, robot in enumerate(scn.robots):
        if robot.id == scn.leader.robot:
            continue
        controller = scn.controller_for(robot.id)
        # the controller's first-order filters: the DSC filter (11), the compensation filter
        for name in ("filter_time", "compensation_filter"):
            taus = getattr(controller, name, None)
            taus = [taus] if isinstance(taus, float) else taus
            if taus and min(taus) > 0.0:
                own = name in robot.controller
                key = f"robots[{k}].controller.{name}" if own else f"controller.{name}"
                tau = min(taus)
                what = f"the filter time constant {tau:g} s"
                scales.append(_cost.TimeScale(key, stability * tau, t_final, what))
    state = sum(int(np.size(leaf)) for leaf in jax.tree.leaves(built.y0))
    return _cost.Demand(
        t_final=t_final,
        sample_rate=built.sample_rate,
        n_robots=built.loop.n_robots,
        n_followers=len(built.loop.followers),
        state_floats=state,
        solver=built.settings.method,
        dt=built.settings.dt,
        max_steps=built.settings.max_steps,
        segment=built.settings.segment,
        jumps=tuple(jumps),
        time_scales=tuple(scales),
    )


def check_cost(built: BuiltScenario, given: Scenario | None = None) -> _cost.RunCost:
    """The run's cost estimate; ScenarioError if this machine cannot afford it. The chunk plan
    (the longest chunk, for the steps one chunk needs) is looked at only once the counts fit."""
    demand = run_demand(built, given)
    problems = _cost.problems(demand) + _sampled_problems(built)
    if not problems:
        demand = dataclasses.replace(demand, longest_chunk=_longest_chunk(built))
        problems = _cost.problems(demand)
    if problems:
        raise ScenarioError(built.scenario._source, [Problem(k, m) for k, m in problems])
    return _cost.estimate(demand)


# sampling events of one run: ~5 min at the 55 us an event of paper-sine costs here (~0.5 GB
# of event table); plant steps: ~5 min at ~5 us each; packets buffered: ~1 GB
MAX_EVENTS = 5 * 10**6
MAX_PLANT_STEPS = 5 * 10**7
MAX_PACKET_SLOTS = 10**7


def _sampled_problems(built: BuiltScenario) -> list[tuple[str, str]]:
    """A sampled-data run's events (each instant of each phase, and the outputs) must fit."""
    if built.sampled is None or built.hardware is None:
        return []
    rate, plant_step = float(built.hardware.control_rate), built.sampled.plant_step
    phases = len(set(built.hardware.offsets) | {0.0})
    events = (built.t_final * rate + 1) * phases + built.t_final * built.sample_rate
    if events > MAX_EVENTS:
        return [
            (
                "sim.control_rate",
                f"{rate:g} Hz over sim.t_final = {built.t_final:g} s gives {events:.3g} "
                f"sampling events (at most {MAX_EVENTS:.0e}, about 5 minutes here): lower "
                "the rate or t_final",
            )
        ]
    longest = min(1.0 / rate, 1.0 / built.sample_rate)
    lags = None if built.loop.actuators is None else built.loop.actuators.lag
    if lags is not None and np.any(np.isfinite(np.asarray(lags))):
        plant_step = min(plant_step, float(np.nanmin(np.asarray(lags))) / 2)  # as in substeps
    steps = events * max(1.0, np.ceil(longest / plant_step))
    if steps > MAX_PLANT_STEPS:
        return [
            (
                "sim.plant_step",
                f"{plant_step:g} s gives {steps:.3g} plant steps over the run (at most "
                f"{MAX_PLANT_STEPS:.0e}, about 5 minutes here): raise it",
            )
        ]
    net = built.hardware.network
    if net is not None:
        n_f = len(built.loop.followers)
        for key, slots in (("network.delay", net.in_flight), ("attacks", net.kept)):
            if slots * n_f > MAX_PACKET_SLOTS:
                what = ("delay + jitter", "in flight") if key == "network.delay" else (
                    "a replay's lag", "of history")  # fmt: skip
                return [
                    (
                        key,
                        f"{what[0]} at the message rate keeps {slots:.3g} packets {what[1]} per "
                        f"link (at most {MAX_PACKET_SLOTS / n_f:.3g}): shorten it",
                    )
                ]
    return []


def _longest_chunk(built: BuiltScenario) -> float:
    """The longest interval between chunk boundaries (discontinuities, segment ends)."""
    t_final = built.t_final
    jumps = built.loop.discontinuities()
    inner = jumps[(jumps > 0.0) & (jumps < t_final)]
    splits = segment_splits(t_final, built.settings.segment)
    edges = np.unique(np.concatenate([[0.0, t_final], inner, splits]))
    return float(np.max(np.diff(edges))) if len(edges) > 1 else t_final
