"""The scenario file format (TOML), validated with pydantic.

Strict: unknown keys are errors, numbers must be finite, physical quantities positive, the
formation a tree. Angles may be written as numbers (radians) or as multiples of pi
("pi/4", "-pi/2", "0.5*pi"). docs/scenario-format.md is the reference of every key.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import pydantic
from pydantic import (
    Field,
    create_model,
    model_validator,
)

from .controllers import CONTROLLER_KINDS, ControllerSpec, SecureSpec, merge_controller
from .types import Angle, Finite, NonNegative, Positive, Strict, Time


# ---------------------------------------------------------------- signals of time
class _Windowed(Strict):
    start: Annotated[Time, Field(description="window start [s]")] = -math.inf
    end: Annotated[Time, Field(description="window end [s]")] = math.inf

    @model_validator(mode="after")
    def _window(self):
        if math.isnan(self.start) or math.isnan(self.end):
            raise ValueError("start and end must be numbers")
        if not self.start < self.end:
            raise ValueError(f"start ({self.start}) must be before end ({self.end})")
        return self


class ConstantSignal(_Windowed):
    kind: Literal["constant"]
    value: Finite


class _Periodic(_Windowed):
    amplitude: Finite
    frequency: Annotated[NonNegative | None, Field(description="[Hz]")] = None
    angular_frequency: Annotated[NonNegative | None, Field(description="[rad/s]")] = None
    phase: Angle = 0.0
    offset: Finite = 0.0

    @model_validator(mode="after")
    def _one_frequency(self):
        if (self.frequency is None) == (self.angular_frequency is None):
            raise ValueError("give exactly one of frequency [Hz] or angular_frequency [rad/s]")
        return self

    @property
    def hz(self) -> float:
        if self.frequency is not None:
            return self.frequency
        return self.angular_frequency / (2.0 * math.pi)


class SineSignal(_Periodic):
    """offset + amplitude sin(2 pi f t + phase)."""

    kind: Literal["sine"]


class CosineSignal(_Periodic):
    """offset + amplitude cos(2 pi f t + phase)."""

    kind: Literal["cosine"]


class PulseSignal(_Windowed):
    """Rectangular pulses values[k] on [times[k], times[k] + width)."""

    kind: Literal["pulses"]
    times: list[Finite]
    values: list[Finite]
    width: Positive = 0.1

    @model_validator(mode="after")
    def _same_length(self):
        if len(self.times) != len(self.values):
            raise ValueError(
                f"times ({len(self.times)}) and values ({len(self.values)}) differ in length"
            )
        return self


SignalSpec = Annotated[
    ConstantSignal | SineSignal | CosineSignal | PulseSignal, Field(discriminator="kind")
]


# ------------------------------------------------- robots (controller kinds: controllers.py)
class RobotParamsSpec(Strict):
    """Physical parameters (paper's reference [30]); SI units."""

    R: Positive = 0.75
    r: Positive = 0.15
    c: NonNegative = 0.3
    m_b: Positive = 30.0
    m_w: Positive = 1.0
    J_c: Positive = 15.625
    J_w: Positive = 0.005
    J_m: NonNegative = 0.0025
    d1: NonNegative = 5.0
    d2: NonNegative = 5.0


def _overrides_of(model: type[Strict], name: str) -> type[Strict]:
    """The same keys as `model`, each optional (None = take the scenario-wide value)."""
    fields = {
        k: ((Annotated[f.annotation, *f.metadata] if f.metadata else f.annotation) | None, None)
        for k, f in model.model_fields.items()
    }
    return create_model(name, __base__=Strict, **fields)


RobotParamsOverride = _overrides_of(RobotParamsSpec, "RobotParamsOverride")


class RobotSpec(Strict):
    id: Annotated[int, Field(ge=0)]
    pose: Annotated[list[Angle], Field(min_length=3, max_length=3)]
    velocity: Annotated[list[Finite], Field(min_length=2, max_length=2)] = Field(
        default_factory=lambda: [0.0, 0.0]
    )
    params: RobotParamsOverride = Field(default_factory=lambda: RobotParamsOverride())
    # a table of controller keys merged into the scenario-wide [controller] (a different `kind`
    # replaces it); validated with the rest of the scenario
    controller: dict[str, Any] = Field(default_factory=dict)


class LeaderSpec(Strict):
    robot: Annotated[int, Field(ge=0)]
    v: list[SignalSpec] = Field(default_factory=list)
    omega: list[SignalSpec] = Field(default_factory=list)


class EdgeSpec(Strict):
    leader: Annotated[int, Field(ge=0)]
    follower: Annotated[int, Field(ge=0)]
    l_d: Positive | None = None
    psi_d: Angle | None = None
    sensor_offset: Positive | None = None


class FormationSpec(Strict):
    l_d: Positive = 3.0
    psi_d: Angle = 0.0
    sensor_offset: Positive = 0.3
    edges: list[EdgeSpec] = Field(min_length=1)


class AttackSpec(Strict):
    transmitter: Annotated[int, Field(ge=0)]
    receiver: Annotated[int | None, Field(ge=0)] = None  # None: every follower of transmitter
    field: Literal["v", "omega", "theta"]
    signal: SignalSpec


class DisturbanceSpec(Strict):
    robots: list[Annotated[int, Field(ge=0)]] | None = None  # None: every follower
    wheel: Literal["right", "left"]
    signal: SignalSpec


class SimSpec(Strict):
    t_final: Positive = 80.0
    sample_rate: Positive = 100.0
    solver: Literal["tsit5", "dopri5", "dopri8", "rk4", "heun", "euler"] = "tsit5"
    rtol: Positive = 1e-6
    atol: Positive = 1e-8
    dt: Positive = 1e-3
    max_steps: Annotated[int, Field(gt=0)] = 2_000_000
    seed: Annotated[int, Field(ge=0)] = 0
    min_distance: Positive = 0.05
    max_speed: Positive = 50.0
    max_position: Positive = 1e5


class Scenario(Strict):
    """A complete scenario: robots, formation, leader motion, network attacks, disturbances,
    controllers and simulation settings."""

    name: str = "scenario"
    description: str = ""
    sim: SimSpec = Field(default_factory=SimSpec)
    robot_params: RobotParamsSpec = Field(default_factory=RobotParamsSpec)
    controller: ControllerSpec = Field(default_factory=SecureSpec)
    robots: list[RobotSpec] = Field(min_length=2)
    leader: LeaderSpec
    formation: FormationSpec
    attacks: list[AttackSpec] = Field(default_factory=list)
    disturbances: list[DisturbanceSpec] = Field(default_factory=list)

    @model_validator(mode="after")
    def _consistent(self):
        problems: list[tuple[str, str]] = []
        ids = [r.id for r in self.robots]
        seen: set[int] = set()
        for k, rid in enumerate(ids):
            if rid in seen:
                problems.append((f"robots[{k}].id", f"duplicate robot id {rid}"))
            seen.add(rid)
        known = set(ids)
        if self.leader.robot not in known:
            problems.append(("leader.robot", f"unknown robot id {self.leader.robot}"))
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
        for rid in ids:
            if rid != self.leader.robot and rid not in parent and rid in known:
                problems.append(("formation.edges", f"robot {rid} has no leader"))
        for rid in parent:  # cycles
            node, path = rid, []
            while node in parent and node not in path:
                path.append(node)
                node = parent[node]
            if node in path:
                cycle = " -> ".join(str(n) for n in [*path[path.index(node) :], node])
                problems.append(("formation.edges", f"cycle {cycle}"))
                break
        links = set(parent.items())  # (follower, leader)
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
        for k, dspec in enumerate(self.disturbances):
            for rid in dspec.robots or []:
                if rid not in parent:
                    problems.append((f"disturbances[{k}].robots", f"robot {rid} is not a follower"))
        for k, robot in enumerate(self.robots):
            if robot.controller:
                try:
                    self.controller_for(robot.id)
                except pydantic.ValidationError as exc:
                    for err in exc.errors(include_url=False):
                        loc = _display_loc(err["loc"])
                        problems.append((f"robots[{k}].controller{loc}", _message(err)))
        if problems:
            raise ScenarioConsistencyError(problems)
        return self

    def controller_for(self, robot_id: int) -> ControllerSpec:
        """The controller spec of one follower: [controller] merged with the robot's override."""
        robot = next(r for r in self.robots if r.id == robot_id)
        return merge_controller(self.controller, robot.controller)

    # convenience views used by the builder
    def parent_of(self) -> dict[int, int]:
        return {e.follower: e.leader for e in self.formation.edges}


def _display_loc(loc) -> str:
    """pydantic loc inside a controller table -> '.key[0].sub' (union tags dropped)."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part not in CONTROLLER_KINDS:
            out += f".{part}"
    return out


def _message(err) -> str:
    if err["type"] == "extra_forbidden":
        return f"unknown key {err['loc'][-1]!r}"
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "missing":
        return "required key is missing"
    given = err.get("input")
    return msg if isinstance(given, dict | list) else f"{msg} (got {given!r})"


class ScenarioConsistencyError(ValueError):
    """Cross-field problems, each with its key path."""

    def __init__(self, problems: list[tuple[str, str]]):
        self.problems = problems
        super().__init__("; ".join(f"{k}: {m}" for k, m in problems))
