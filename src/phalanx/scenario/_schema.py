"""The scenario file format (TOML), validated with pydantic.

Strict: unknown keys are errors, numbers must be finite, physical quantities positive, the
formation a tree. Angles may be written as numbers (radians) or as multiples of pi
("pi/4", "-pi/2", "0.5*pi"). docs/scenario-format.md is the reference of every key.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Mapping, Sequence
from typing import Annotated, Any, Literal

import pydantic
from pydantic import (
    AfterValidator,
    BeforeValidator,
    Discriminator,
    Field,
    SerializeAsAny,
    Tag,
    create_model,
    model_validator,
)

from .. import _registry
from ..robots._leader import initial_heading, waypoint_problems
from ._controllers import SecureSpec, merge_table
from ._fleet import FleetSpec
from ._hardware import (
    ActuatorsSpec,
    DosAttackSpec,
    NetworkSpec,
    ReplayAttackSpec,
    SensorsSpec,
)
from ._kinds import ControllerTable, DetectorTable, PlantTable, SafetyTable, SignalTable
from ._plants import KinematicPlantSpec, TorquePlantSpec
from ._plausible import meaningless
from ._problems import ScenarioConsistencyError, problems_from
from ._safety import ObstacleSpec, safety_problems
from ._types import (
    AbsoluteTolerance,
    Angle,
    Damping,
    Duration,
    Finite,
    Inertia,
    InertiaOrZero,
    Instant,
    Latency,
    Length,
    LengthOrZero,
    Mass,
    Position,
    PositionLimit,
    Positive,
    Range,
    Rate,
    RelativeTolerance,
    RobotId,
    Speed,
    Strict,
    range_of,
)

SignalSpec = SerializeAsAny[SignalTable]  # any registered signal kind (scenario/_signal_kinds.py)


# ------------------------------------------- values that may be a number or a table (tagged)
def _shape(tag_key: str | None):
    """A pydantic discriminator: numbers are tagged 'number', lists 'list', None 'none', tables
    by their `tag_key` entry (missing: no tag, reported as a missing key), or 'table' if
    `tag_key` is None."""

    def shape(value):
        if isinstance(value, dict):
            return value.get(tag_key) if tag_key else "table"
        if isinstance(value, pydantic.BaseModel):
            return getattr(value, tag_key) if tag_key else "table"
        if isinstance(value, list | tuple):
            return "list"
        return "none" if value is None else "number"

    shape.__name__ = f"by_{tag_key or 'shape'}"
    return shape


def tagged(tag_key: str | None, optional: bool, **members):
    """Union of `members` ({tag: type}) chosen by value shape; `optional` adds None."""
    items = [Annotated[tp, Tag(tag)] for tag, tp in members.items()]
    if optional:
        items.append(Annotated[None, Tag("none")])
    return Annotated[typing.Union[tuple(items)], Discriminator(_shape(tag_key))]  # noqa: UP007


# --------------------------------------------------------- robot parameters, with uncertainty
class UniformDist(Strict):
    """Uniform on [low, high], or on nominal (1 -+ relative)."""

    dist: Literal["uniform"]
    low: Finite | None = None
    high: Finite | None = None
    nominal: Finite | None = None
    relative: Annotated[Positive | None, Field(lt=1)] = None

    @model_validator(mode="after")
    def _one_form(self):
        bounds = self.low is not None or self.high is not None
        rel = self.nominal is not None or self.relative is not None
        if (
            bounds == rel
            or (bounds and None in (self.low, self.high))
            or None in ((self.nominal, self.relative) if rel else ())
        ):
            raise ValueError("give either low and high, or nominal and relative")
        low, high = self.support
        if not low < high:
            raise ValueError(f"low ({low}) must be below high ({high})")
        return self

    @property
    def support(self) -> tuple[float, float]:
        if self.low is not None:
            assert self.high is not None  # _one_form: low and high together
            return self.low, self.high
        assert self.nominal is not None and self.relative is not None  # _one_form: or these
        a, b = self.nominal * (1 - self.relative), self.nominal * (1 + self.relative)
        return min(a, b), max(a, b)

    @property
    def centre(self) -> float:
        low, high = self.support
        return self.nominal if self.nominal is not None else 0.5 * (low + high)


class NormalDist(Strict):
    """Normal(mean, std) truncated to the parameter's admissible range (rejection sampling)."""

    dist: Literal["normal"]
    mean: Finite
    std: Positive

    @property
    def support(self) -> tuple[float, float]:
        return self.mean, math.inf  # the mean must be admissible: see _admissible

    @property
    def centre(self) -> float:
        return self.mean


Distribution = UniformDist | NormalDist


class Support(typing.NamedTuple):
    """Admissible values of a physical parameter: > 0 (strict) or >= 0, and within its valid
    range (`limits`, docs/scenario-format.md "Valid ranges")."""

    strict: bool
    limits: Range

    def admits(self, x: float) -> bool:
        positive = x > 0.0 if self.strict else x >= 0.0
        return positive and self.limits.low <= x <= self.limits.high

    def check(self, value):
        """A distribution must put all its mass on admissible values (uniform: its range; normal:
        the mean, the normal being truncated to the valid range, with a std no wider than that
        range, so that a draw is accepted often), so that every draw is a valid parameter."""
        if not isinstance(value, UniformDist | NormalDist):
            return value
        low = value.support[0]
        if not (low > 0.0 if self.strict else low >= 0.0):
            what = "low end of the range" if value.dist == "uniform" else "mean"
            bound = "greater than 0" if self.strict else "at least 0"
            raise ValueError(f"the {what} ({low:g}) must be {bound}")
        lim = self.limits
        within = f"between {lim.low:g} and {lim.high:g}{f' {lim.unit}' if lim.unit else ''}"
        if isinstance(value, UniformDist):
            a, b = value.support
            if not (lim.low <= a and b <= lim.high):
                raise ValueError(f"the range [{a:g}, {b:g}] must lie {within}")
        else:
            if not lim.low <= value.mean <= lim.high:
                raise ValueError(f"the mean ({value.mean:g}) must lie {within}")
            if value.std > lim.high - lim.low:
                raise ValueError(
                    f"the std ({value.std:g}) must be at most the width of the range {within}"
                )
        return value


def param(number, strict: bool, optional: bool = False):
    """A robot parameter of quantity `number` (a ranged type of _types): a number or a
    distribution of admissible values."""
    limits = range_of(number)
    assert limits is not None  # every robot parameter has a valid range
    support = Support(strict, limits)
    union = tagged("dist", optional, number=number, uniform=UniformDist, normal=NormalDist)
    return Annotated[union, AfterValidator(support.check), support]


# each robot parameter's quantity, and whether it must be > 0 (strict) or may be 0
PARAM_QUANTITIES = {
    "R": (Length, True),
    "r": (Length, True),
    "c": (LengthOrZero, False),
    "m_b": (Mass, True),
    "m_w": (Mass, True),
    "J_c": (Inertia, True),
    "J_w": (Inertia, True),
    "J_m": (InertiaOrZero, False),
    "d1": (Damping, False),
    "d2": (Damping, False),
}


class RobotParamsSpec(Strict):
    """Physical parameters (paper's reference [30]); SI units. Each may be a distribution,
    sampled by `resolve` (from sim.seed, the robot id and the parameter name)."""

    # param(...), reference(...), LengthRef, AngleRef: pydantic types built when the module is
    # imported, which mypy cannot evaluate as annotations
    R: param(*PARAM_QUANTITIES["R"]) = 0.75  # type: ignore[valid-type]
    r: param(*PARAM_QUANTITIES["r"]) = 0.15  # type: ignore[valid-type]
    c: param(*PARAM_QUANTITIES["c"]) = 0.3  # type: ignore[valid-type]
    m_b: param(*PARAM_QUANTITIES["m_b"]) = 30.0  # type: ignore[valid-type]
    m_w: param(*PARAM_QUANTITIES["m_w"]) = 1.0  # type: ignore[valid-type]
    J_c: param(*PARAM_QUANTITIES["J_c"]) = 15.625  # type: ignore[valid-type]
    J_w: param(*PARAM_QUANTITIES["J_w"]) = 0.005  # type: ignore[valid-type]
    J_m: param(*PARAM_QUANTITIES["J_m"]) = 0.0025  # type: ignore[valid-type]
    d1: param(*PARAM_QUANTITIES["d1"]) = 5.0  # type: ignore[valid-type]
    d2: param(*PARAM_QUANTITIES["d2"]) = 5.0  # type: ignore[valid-type]

    @classmethod
    def support(cls, name: str) -> Support:
        return next(m for m in cls.model_fields[name].metadata if isinstance(m, Support))


_override_fields: dict[str, Any] = {
    k: (param(*PARAM_QUANTITIES[k], optional=True), None) for k in RobotParamsSpec.model_fields
}
RobotParamsOverride = create_model("RobotParamsOverride", __base__=Strict, **_override_fields)


def _plant_shorthand(value):
    """`plant = "kinematic"` is `plant = { kind = "kinematic" }`."""
    return {"kind": value} if isinstance(value, str) else value


class RobotSpec(Strict):
    id: RobotId
    pose: Annotated[list[Angle], Field(min_length=3, max_length=3)]
    velocity: Annotated[list[Finite], Field(min_length=2, max_length=2)] = Field(
        default_factory=lambda: [0.0, 0.0]
    )
    params: RobotParamsOverride = Field(default_factory=lambda: RobotParamsOverride())
    # a table of controller keys merged into the scenario-wide [controller] (a different `kind`
    # replaces it); validated with the rest of the scenario
    controller: dict[str, Any] = Field(default_factory=dict)
    # the robot's body, merged into the scenario-wide [plant] likewise ("kinematic" = a table
    # with that kind only)
    plant: Annotated[dict[str, Any], BeforeValidator(_plant_shorthand)] = Field(
        default_factory=dict
    )
    # keys merged into the scenario-wide [sensors] and [actuators] for this follower
    sensors: dict[str, Any] = Field(default_factory=dict)
    actuators: dict[str, Any] = Field(default_factory=dict)
    # [s] this follower's sampling instants lag the control period's start by this much
    control_offset: Latency | None = None
    radius: Length | None = None  # [m] the body as a disc (default: the half track width R)


# ---------------------------------------------------------------------------- leader motion
Point = Annotated[list[Position], Field(min_length=2, max_length=2)]


class WaypointPath(Strict):
    """Straight segments between `points`, joined by circular arcs of `turn_radius`, driven at
    constant `speed`; `resolve` turns it into the (v, omega) signals (robots/leader.py)."""

    kind: Literal["waypoints"]
    points: Annotated[list[Point], Field(min_length=2)]
    speed: Speed
    turn_radius: Length

    @model_validator(mode="after")
    def _feasible(self):
        problems = waypoint_problems(self.points, self.turn_radius)
        if problems:
            raise ScenarioConsistencyError(problems)
        return self


class LeaderSpec(Strict):
    robot: RobotId
    v: list[SignalSpec] = Field(default_factory=list)
    omega: list[SignalSpec] = Field(default_factory=list)
    path: WaypointPath | None = None

    @model_validator(mode="after")
    def _one_motion(self):
        if self.path is not None and (self.v or self.omega):
            raise ValueError("give either path or the v/omega signals, not both")
        return self


# ------------------------------------------------------------------------------- formation
class _Transition(Strict):
    """A C2-smooth change of a reference from `from` to `to` over [start, end] (a quintic
    smoothstep, signals.SmoothStep); before `start` the value is `from`, after `end` it is `to`."""

    from_: Annotated[Finite, Field(alias="from")]
    to: Finite
    start: Instant
    end: Instant

    @model_validator(mode="after")
    def _window(self):
        if not self.start < self.end:
            raise ValueError(f"start ({self.start}) must be before end ({self.end})")
        return self


class LengthTransition(_Transition):
    from_: Annotated[Length, Field(alias="from")]
    to: Length


class AngleTransition(_Transition):
    from_: Annotated[Angle, Field(alias="from")]
    to: Angle


def _chained(transitions: list):
    """A list of transitions must be in time order, not overlapping, and continuous (each starts
    from where the previous one ended), so the reference is one C2 function of time."""
    problems = []
    for k in range(1, len(transitions)):
        prev, cur = transitions[k - 1], transitions[k]
        if cur.start < prev.end:
            problems.append(
                (
                    f"[{k}].start",
                    f"starts ({cur.start}) before transition {k - 1} ends ({prev.end})",
                )
            )
        if cur.from_ != prev.to:
            problems.append(
                (
                    f"[{k}].from",
                    f"must equal the previous transition's to ({prev.to}): the "
                    "reference would jump",
                )
            )
    if problems:
        raise ScenarioConsistencyError(problems)
    return transitions


def reference(transition: type[_Transition], number, optional: bool):
    """A reference value: a number, one transition (a table) or a list of transitions."""
    chain = Annotated[list[transition], Field(min_length=1), AfterValidator(_chained)]  # type: ignore[valid-type]
    return tagged(None, optional, number=number, table=transition, list=chain)


LengthRef = reference(LengthTransition, Length, optional=False)
AngleRef = reference(AngleTransition, Angle, optional=False)


class EdgeSpec(Strict):
    leader: RobotId
    follower: RobotId
    l_d: reference(LengthTransition, Length, optional=True) = None  # type: ignore[valid-type]
    psi_d: reference(AngleTransition, Angle, optional=True) = None  # type: ignore[valid-type]
    sensor_offset: Length | None = None


class FormationSpec(Strict):
    l_d: LengthRef = 3.0  # type: ignore[valid-type]
    psi_d: AngleRef = 0.0  # type: ignore[valid-type]
    sensor_offset: Length = 0.3
    edges: list[EdgeSpec] = Field(min_length=1)


class AttackSpec(Strict):
    """False data added to one field of what a leader transmits (eq. 5)."""

    kind: Literal["false-data"] = "false-data"
    transmitter: RobotId
    receiver: RobotId | None = None  # None: every follower of transmitter
    field: Literal["v", "omega", "theta"]
    signal: SignalSpec


def _attack_kind(value):
    if isinstance(value, dict):
        return value.get("kind", "false-data")
    return getattr(value, "kind", "false-data")


AttackEntry = Annotated[
    Annotated[AttackSpec, Tag("false-data")]
    | Annotated[DosAttackSpec, Tag("dos")]
    | Annotated[ReplayAttackSpec, Tag("replay")],
    Discriminator(_attack_kind),
]


class DisturbanceSpec(Strict):
    robots: list[RobotId] | None = None  # None: every follower
    wheel: Literal["right", "left"]
    signal: SignalSpec


MAX_STEPS = 10**9
SEED_MAX = 2**63 - 1

# dt <= STABLE_STEP[solver] * min(filter_time) for the fixed-step methods (see _step_size_problems)
STABLE_STEP = {"rk4": 2.5, "heun": 1.8, "euler": 1.8}


class SimSpec(Strict):
    t_final: Duration = 80.0
    sample_rate: Rate = 100.0
    solver: Literal["tsit5", "dopri5", "dopri8", "rk4", "heun", "euler"] = "tsit5"
    rtol: RelativeTolerance = 1e-6
    atol: AbsoluteTolerance = 1e-8
    dt: Duration = 1e-3
    # at most 1e9 steps per chunk (hours of stepping); a 64-bit seed (numpy's SeedSequence)
    max_steps: Annotated[int, Field(gt=0, le=MAX_STEPS)] = 2_000_000
    seed: Annotated[int, Field(ge=0, le=SEED_MAX)] = 0
    min_distance: Length = 0.05
    max_speed: Speed = 50.0
    max_position: PositionLimit = 1e5
    # sampled-data control (docs/hardware.md): None, the paper's continuous controller
    control_rate: Rate | None = None
    control_offsets: Literal["synchronous", "staggered"] = "synchronous"
    controller_update: Literal["exact-filter", "euler"] = "exact-filter"
    plant_step: Duration = 0.01  # [s] the longest plant step between sampling instants
    plant_solver: Literal["rk4", "heun", "euler"] = "rk4"


def _plant_input(plant: PlantTable | None) -> str | None:
    """ "torque" or "velocity": what the plant kind's implementation takes."""
    kind = _registry.plants.get(plant.kind) if plant is not None else None
    return kind.implementation.input if kind is not None else None


def _plant_stepping(plant: PlantTable | None) -> str | None:
    """ "rates", "step" or "host": how the plant kind's implementation moves (plants/_base.py)."""
    kind = _registry.plants.get(plant.kind) if plant is not None else None
    return getattr(kind.implementation, "stepping", "rates") if kind is not None else None


def _torque_by_default(value):
    """A [plant] table without `kind` is the paper's torque-level robot; a name is its kind."""
    value = _plant_shorthand(value)
    if isinstance(value, dict) and "kind" not in value:
        return {"kind": "torque", **value}
    return value


def _secure_by_default(value):
    """A [controller] table without `kind` is the paper's secure controller."""
    if isinstance(value, dict) and "kind" not in value:
        return {"kind": "secure", **value}
    return value


class Scenario(Strict):
    """A complete scenario: robots, formation, leader motion, network attacks, disturbances,
    controllers and simulation settings."""

    name: str = "scenario"
    description: str = ""
    sim: SimSpec = Field(default_factory=SimSpec)
    robot_params: RobotParamsSpec = Field(default_factory=RobotParamsSpec)
    controller: Annotated[SerializeAsAny[ControllerTable], BeforeValidator(_secure_by_default)] = (
        Field(default_factory=SecureSpec)
    )
    plant: Annotated[SerializeAsAny[PlantTable], BeforeValidator(_torque_by_default)] = Field(
        default_factory=TorquePlantSpec
    )
    robots: list[RobotSpec] = Field(min_length=2)
    leader: LeaderSpec
    formation: FormationSpec
    attacks: list[AttackEntry] = Field(default_factory=list)
    disturbances: list[DisturbanceSpec] = Field(default_factory=list)
    sensors: SensorsSpec | None = None
    actuators: ActuatorsSpec | None = None
    network: NetworkSpec | None = None
    fleet: FleetSpec | None = None  # robots as processes (`phalanx fleet`, docs/fleet.md)
    # every follower's on-board attack detector (docs/detection.md); None: no detection
    detector: SerializeAsAny[DetectorTable] | None = None
    obstacles: list[ObstacleSpec] = Field(default_factory=list)  # docs/safety.md
    # the safety filter between the followers' controllers and their bodies; None: none
    safety: SerializeAsAny[SafetyTable] | None = None
    _source: str = pydantic.PrivateAttr(default="<scenario>")  # the file it was read from

    def __eq__(self, other: object) -> bool:
        """Equal keys and values; where a scenario was read from is not part of it."""
        if not isinstance(other, Scenario):
            return NotImplemented
        return self.__dict__ == other.__dict__

    def replace(self, changes: Mapping[str, Any] | Sequence[str]) -> Scenario:
        """A validated copy with `changes` applied: a mapping of key paths to values
        (`{"controller.k1": 10, "robots[1].plant": "kinematic"}`) or `--set` strings
        (`["controller.k1=10"]`). Raises ScenarioError naming the key of a bad value."""
        from ._load import validate_scenario, with_overrides

        data = self.model_dump(mode="python", by_alias=True, exclude_none=True)
        return validate_scenario(with_overrides(data, changes, self._source), self._source)

    def to_toml(self) -> str:
        """The fully resolved scenario (defaults filled in, random quantities drawn) as TOML,
        which re-runs bit for bit."""
        from ._load import scenario_to_toml

        return scenario_to_toml(self)

    def resolved(self) -> Scenario:
        """The same scenario with plain numbers only (see to_toml)."""
        from ._load import resolve

        return resolve(self)

    @model_validator(mode="after")
    def _consistent(self):
        """Cross-field checks, every problem reported at once (with its key path)."""
        parent, tree_problems = self._formation_tree()
        problems = [
            *self._id_problems(),
            *tree_problems,
            *self._attack_problems(parent),
            *self._disturbance_problems(parent),
            *self._override_problems(),
            *self._plant_problems(parent),
            *self._leader_start_problems(index=[r.id for r in self.robots]),
            *self._step_size_problems(),
            *self._hardware_problems(parent),
            *self._fleet_problems(),
            *self._detector_problems(),
            *safety_problems(self, parent),
            *meaningless(self),
        ]
        if problems:
            raise ScenarioConsistencyError(problems)
        return self

    def _detector_problems(self) -> list[tuple[str, str]]:
        """A detector runs at a follower's samples: sampled-data control only."""
        if self.detector is not None and self.sim.control_rate is None:
            return [("detector", "a detector runs at each control sample of a follower: set "
                     "sim.control_rate (Hz)")]  # fmt: skip
        return []

    def _fleet_problems(self) -> list[tuple[str, str]]:
        """[fleet] names robots of the scenario."""
        if self.fleet is None:
            return []
        ids = {r.id for r in self.robots}
        return [
            (f"fleet.external[{k}]", f"robot {rid} is not in [[robots]]")
            for k, rid in enumerate(self.fleet.external)
            if rid not in ids
        ]

    def _id_problems(self) -> list[tuple[str, str]]:
        problems, seen = [], set()
        for k, robot in enumerate(self.robots):
            if robot.id in seen:
                problems.append((f"robots[{k}].id", f"duplicate robot id {robot.id}"))
            seen.add(robot.id)
        if self.leader.robot not in seen:
            problems.append(("leader.robot", f"unknown robot id {self.leader.robot}"))
        return problems

    def _formation_tree(self) -> tuple[dict[int, int], list[tuple[str, str]]]:
        """(each follower's leader, the problems of the edges): every robot but the root leader
        follows exactly one robot, and the edges form a tree (no cycle)."""
        known = {r.id for r in self.robots}
        problems: list[tuple[str, str]] = []
        parent: dict[int, int] = {}
        for k, e in enumerate(self.formation.edges):
            for end in ("leader", "follower"):
                if getattr(e, end) not in known:
                    problems.append(
                        (f"formation.edges[{k}].{end}", f"unknown robot id {getattr(e, end)}")
                    )
            if e.leader == e.follower:
                problems.append((f"formation.edges[{k}]", f"robot {e.follower} follows itself"))
            elif e.follower in parent:
                problems.append(
                    (
                        f"formation.edges[{k}].follower",
                        f"robot {e.follower} has two leaders ({parent[e.follower]} and "
                        f"{e.leader}); each follower has exactly one",
                    )
                )
            else:
                parent[e.follower] = e.leader
        if self.leader.robot in parent:
            problems.append(
                ("leader.robot", f"the root leader {self.leader.robot} cannot also be a follower")
            )
        for robot in self.robots:
            if robot.id != self.leader.robot and robot.id not in parent:
                problems.append(("formation.edges", f"robot {robot.id} has no leader"))
        for rid in parent:  # cycles
            node, path = rid, []
            while node in parent and node not in path:
                path.append(node)
                node = parent[node]
            if node in path:
                cycle = " -> ".join(str(n) for n in [*path[path.index(node) :], node])
                problems.append(("formation.edges", f"cycle {cycle}"))
                break
        return parent, problems

    def _attack_problems(self, parent: dict[int, int]) -> list[tuple[str, str]]:
        """Every attack sits on a link of the formation (transmitter -> receiver)."""
        known = {r.id for r in self.robots}
        links = set(parent.items())  # (follower, leader)
        problems = []
        for k, a in enumerate(self.attacks):
            if a.transmitter not in known:
                problems.append((f"attacks[{k}].transmitter", f"unknown robot id {a.transmitter}"))
            elif a.receiver is None:
                if a.transmitter not in parent.values():
                    problems.append(
                        (f"attacks[{k}].transmitter", f"robot {a.transmitter} leads no follower")
                    )
            elif (a.receiver, a.transmitter) not in links:
                problems.append(
                    (f"attacks[{k}]", f"no link {a.transmitter} -> {a.receiver} in the formation")
                )
        return problems

    def _disturbance_problems(self, parent: dict[int, int]) -> list[tuple[str, str]]:
        """A disturbance names followers with wheel torques (a velocity plant takes none)."""
        problems = []
        for k, dspec in enumerate(self.disturbances):
            for rid in dspec.robots or []:
                if rid not in parent:
                    problems.append((f"disturbances[{k}].robots", f"robot {rid} is not a follower"))
                elif _plant_input(self._plant_or_none(rid)) == "velocity":
                    problems.append(
                        (
                            f"disturbances[{k}].robots",
                            f"robot {rid} has a velocity-driven plant "
                            f"({self.plant_for(rid).kind!r}): no wheel torque acts on it",
                        )
                    )
        return problems

    def _override_problems(self) -> list[tuple[str, str]]:
        """A robot's own controller and plant tables, merged into the scenario-wide ones."""
        problems = []
        for k, robot in enumerate(self.robots):
            for what, merged in (("controller", self.controller_for), ("plant", self.plant_for)):
                if not getattr(robot, what):
                    continue
                try:
                    merged(robot.id)
                except pydantic.ValidationError as exc:
                    root = ControllerTable if what == "controller" else PlantTable
                    for p in problems_from(exc, root):
                        sep = "" if not p.path or p.path.startswith("[") else "."
                        problems.append((f"robots[{k}].{what}{sep}{p.path}", p.message))
        return problems

    def _plant_problems(self, parent: dict[int, int]) -> list[tuple[str, str]]:
        """The root leader is a kinematic unicycle driven by its velocity profile; a follower on
        a velocity plant needs a controller that gives a velocity command, and has no velocity
        of its own to start from. A body stepped in discrete time (a physics engine) needs
        sampled-data control."""
        problems = []
        stepped: list[tuple[int, str]] = []
        for k, robot in enumerate(self.robots):
            plant = self._plant_or_none(robot.id)
            if plant is None:
                continue  # reported as an override problem
            if robot.id == self.leader.robot:
                if robot.plant and plant.kind != "kinematic":
                    problems.append(
                        (
                            f"robots[{k}].plant",
                            "the root leader moves with leader.v and leader.omega (a kinematic "
                            f"unicycle): its plant cannot be {plant.kind!r}",
                        )
                    )
                continue
            if robot.id in parent and _plant_stepping(plant) not in (None, "rates"):
                stepped.append((robot.id, plant.kind))
                step = getattr(plant, "timestep", None)
                rate = self.sim.control_rate
                if step is not None and rate is not None and step > 1.0 / rate * (1 + 1e-9):
                    own = isinstance(robot.plant, dict) and "timestep" in robot.plant
                    key = f"robots[{k}].plant.timestep" if own else "plant.timestep"
                    if key not in {path for path, _ in problems}:
                        problems.append(
                            (
                                key,
                                f"{step:g} s is longer than the control period 1/"
                                f"sim.control_rate = {1.0 / rate:g} s: a physics step may not "
                                "span two sampling instants",
                            )
                        )
            if robot.id not in parent or _plant_input(plant) != "velocity":
                continue
            try:
                spec = self.controller_for(robot.id)
            except pydantic.ValidationError:
                continue  # reported as an override problem
            kind = _registry.controllers.get(spec.kind)
            if kind is not None and not kind.implementation.gives_velocity_command():
                problems.append(
                    (
                        f"robots[{k}].plant",
                        f"the plant {plant.kind!r} is driven by a velocity command, and the "
                        f"controller {spec.kind!r} gives torques only "
                        "(FollowerController.velocity_command)",
                    )
                )
            if any(v != 0.0 for v in robot.velocity):
                problems.append(
                    (
                        f"robots[{k}].velocity",
                        f"the plant {plant.kind!r} has no velocity of its own (it moves with its "
                        "controller's command): leave velocity out",
                    )
                )
        if stepped and self.sim.control_rate is None:
            who = ", ".join(f"robot {rid} ({kind!r})" for rid, kind in stepped)
            problems.append(
                (
                    "sim.control_rate",
                    f"the plant of {who} is stepped in discrete time, which only sampled-data "
                    "control drives: set sim.control_rate (Hz)",
                )
            )
        return problems

    def _leader_start_problems(self, index: list[int]) -> list[tuple[str, str]]:
        """A waypoint path is open loop (eq. 2 integrates it from the leader's initial pose), so
        the root leader must start on it: at points[0], facing points[1]."""
        path = self.leader.path
        if path is None or self.leader.robot not in index:
            return []
        k = index.index(self.leader.robot)
        x, y, theta = self.robots[k].pose
        heading = initial_heading(path.points)
        (px, py) = path.points[0]
        turn = math.remainder(theta - heading, 2.0 * math.pi)
        if math.hypot(x - px, y - py) > 1e-6 or abs(turn) > 1e-6:
            return [
                (
                    f"robots[{k}].pose",
                    f"the root leader follows leader.path, so it must start at points[0] facing "
                    f"points[1]: pose = [{px!r}, {py!r}, {heading!r}]",
                )
            ]
        return []

    def _step_size_problems(self) -> list[tuple[str, str]]:
        """A fixed-step method must be stable on the fastest mode of the closed loop, the DSC
        filter Gamma alpha_f' + alpha_f = alpha (eq. 11), eigenvalue -1/tau: explicit RK4 is stable
        for dt/tau <= 2.785 and Euler and Heun for dt/tau <= 2 on the negative real axis; we ask
        for a 10 % margin (STABLE_STEP). Adaptive methods choose their own step."""
        factor = STABLE_STEP.get(self.sim.solver)
        if factor is None:
            return []
        followers = [r for r in self.robots if r.id != self.leader.robot]
        taus: dict[str, float] = {}
        try:  # a kind without a filter_time declares no time constant to check
            for r in followers:
                spec = self.controller_for(r.id)
                taus["filter_time"] = min(taus.get("filter_time", math.inf),
                                          *getattr(spec, "filter_time", [math.inf]))  # fmt: skip
                lowpass = getattr(spec, "compensation_filter", 0.0)  # secure: 0 = no filter
                if lowpass > 0.0:
                    taus["compensation_filter"] = min(taus.get("compensation_filter", lowpass),
                                                      lowpass)  # fmt: skip
        except pydantic.ValidationError:
            return []  # reported as a controller problem
        name, tau = min(taus.items(), key=lambda kv: kv[1], default=("filter_time", math.inf))
        if self.sim.dt > factor * tau:
            return [
                (
                    "sim.dt",
                    f"{self.sim.dt:g} s is too large for the fixed-step solver "
                    f"{self.sim.solver!r}: it must be at most {factor:g} x the smallest "
                    f"controller {name} ({tau:g} s), i.e. {factor * tau:g} s",
                )
            ]
        return []

    def _hardware_problems(self, parent: dict[int, int]) -> list[tuple[str, str]]:
        """Sensors, packets and packet attacks exist at sampling instants only; per-robot tables
        belong to followers and validate; the message rate divides the control rate."""
        rate = self.sim.control_rate
        problems = []
        sampled_only = [
            ("sensors", self.sensors is not None),
            ("network", self.network is not None),
        ]
        sampled_only += [
            (f"attacks[{k}]", a.kind != "false-data") for k, a in enumerate(self.attacks)
        ]
        sampled_only += [
            (f"robots[{k}].{key}", bool(getattr(r, key)) if key != "control_offset"
             else r.control_offset is not None)
            for k, r in enumerate(self.robots) for key in ("sensors", "control_offset")
        ]  # fmt: skip
        for key, used in sampled_only:
            if used and rate is None:
                problems.append(
                    (key, "needs sim.control_rate: it acts at the controllers' sampling instants")
                )
        for k, robot in enumerate(self.robots):
            if robot.id == self.leader.robot:
                for key in ("sensors", "actuators", "control_offset"):
                    if getattr(robot, key) not in ({}, None):
                        problems.append(
                            (f"robots[{k}].{key}", "the root leader runs no controller")
                        )
                continue
            for key, spec in (("sensors", SensorsSpec), ("actuators", ActuatorsSpec)):
                if getattr(robot, key):
                    try:
                        self.hardware_for(robot.id, key)
                    except pydantic.ValidationError as exc:
                        for p in problems_from(exc, spec):
                            problems.append((f"robots[{k}].{key}.{p.path}", p.message))
            off = robot.control_offset
            if off is not None and rate is not None and off >= 1.0 / rate:
                problems.append(
                    (f"robots[{k}].control_offset",
                     f"{off:g} s must be less than the control period 1/control_rate = "
                     f"{1.0 / rate:g} s")
                )  # fmt: skip
        links = set(parent.items())
        for k, link in enumerate(self.network.links if self.network else []):
            ends = [(link.receiver, link.transmitter)] if link.receiver is not None else [
                (f, lead) for f, lead in parent.items() if lead == link.transmitter
            ]  # fmt: skip
            if not ends or any(e not in links for e in ends):
                problems.append((f"network.links[{k}]", "names no link of the formation"))
        for key, opts in self._link_option_tables():
            if opts.message_rate is not None and rate is not None:
                ratio = rate / opts.message_rate
                if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-9 * ratio:
                    problems.append(
                        (f"{key}.message_rate",
                         f"{opts.message_rate:g} Hz must divide the control rate "
                         f"{rate:g} Hz (a packet every whole number of control periods)")
                    )  # fmt: skip
        return problems

    def _link_option_tables(self):
        if self.network is None:
            return []
        return [("network", self.network)] + [
            (f"network.links[{k}]", link) for k, link in enumerate(self.network.links)
        ]

    def hardware_for(self, robot_id: int, key: str):
        """A follower's [sensors] or [actuators] merged with its own table (None: left out)."""
        robot = next(r for r in self.robots if r.id == robot_id)
        spec_cls = SensorsSpec if key == "sensors" else ActuatorsSpec
        base = getattr(self, key)
        own = getattr(robot, key)
        if base is None and not own:
            return None
        data = base.model_dump(exclude_none=True) if base is not None else {}
        for name, value in own.items():
            merge = isinstance(value, dict) and isinstance(data.get(name), dict)
            data[name] = {**data[name], **value} if merge else value
        return spec_cls.model_validate(data)

    def controller_for(self, robot_id: int) -> ControllerTable:
        """The controller spec of one follower: [controller] merged with the robot's override."""
        robot = next(r for r in self.robots if r.id == robot_id)
        return merge_table(ControllerTable, self.controller, robot.controller)

    def plant_for(self, robot_id: int) -> PlantTable:
        """The plant of one robot: [plant] merged with the robot's own `plant`; the root leader
        is the kinematic unicycle unless it names its own."""
        robot = next(r for r in self.robots if r.id == robot_id)
        if robot_id == self.leader.robot and not robot.plant:
            return KinematicPlantSpec()
        return merge_table(PlantTable, self.plant, robot.plant)

    def _plant_or_none(self, robot_id: int) -> PlantTable | None:
        """The robot's plant, None if the robot or its plant table is invalid (reported by
        their own checks)."""
        if all(r.id != robot_id for r in self.robots):
            return None
        try:
            return self.plant_for(robot_id)
        except pydantic.ValidationError:
            return None

    # convenience views used by the builder
    def parent_of(self) -> dict[int, int]:
        return {e.follower: e.leader for e in self.formation.edges}
