"""[[obstacles]], robots' radii and [safety]: their tables, their checks against the rest of
the scenario, and the engine's `Safety` built from them (docs/safety.md)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Annotated, Literal

import jax.numpy as jnp
import numpy as np
from pydantic import Discriminator, Field, Tag, model_validator

from .. import _registry
from .._signals import SignalSum
from ..safety._obstacles import Motion, Obstacles
from ..safety._setup import Safety
from ._kinds import SignalTable
from ._types import Length, Position, Strict

if TYPE_CHECKING:
    from ._schema import Scenario

Point = Annotated[list[Position], Field(min_length=2, max_length=2)]


class MotionSpec(Strict):
    """An obstacle's rigid offset from where it is placed: x(t) and y(t) [m], each a sum of
    signals (as the leader's v and omega)."""

    x: list[SignalTable] = Field(default_factory=list)
    y: list[SignalTable] = Field(default_factory=list)


class _Obstacle(Strict):
    name: str = ""
    motion: MotionSpec | None = None


class CircleSpec(_Obstacle):
    """A disc: `center` [x, y] and `radius` [m]."""

    kind: Literal["circle"]
    center: Point
    radius: Length


class PolygonSpec(_Obstacle):
    """A closed polygon through `points` (at least three; any shape, not self-crossing)."""

    kind: Literal["polygon"]
    points: Annotated[list[Point], Field(min_length=3)]

    @model_validator(mode="after")
    def _area(self):
        if abs(_signed_area(np.asarray(self.points))) <= 0.0:
            raise ValueError("the polygon's points are on one line (no area)")
        return self


class WallSpec(_Obstacle):
    """A wall: the open chain of segments through `points` (at least two), of no thickness."""

    kind: Literal["wall"]
    points: Annotated[list[Point], Field(min_length=2)]

    @model_validator(mode="after")
    def _lengths(self):
        p = np.asarray(self.points)
        if np.any(np.hypot(*np.diff(p, axis=0).T) <= 0.0):
            raise ValueError("two consecutive points of the wall are the same")
        return self


def _obstacle_kind(value):
    return value.get("kind") if isinstance(value, dict) else getattr(value, "kind", None)


ObstacleSpec = Annotated[
    Annotated[CircleSpec, Tag("circle")]
    | Annotated[PolygonSpec, Tag("polygon")]
    | Annotated[WallSpec, Tag("wall")],
    Discriminator(_obstacle_kind),
]


def _signed_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _segments(spec) -> np.ndarray:
    p = np.asarray(spec.points, np.float64)
    if spec.kind == "polygon":
        p = np.vstack([p, p[:1]])
    return np.hstack([p[:-1], p[1:]])


def _inside_polygon(point: np.ndarray, poly: np.ndarray) -> bool:
    """Even-odd rule."""
    x, y = point
    inside = False
    for (x0, y0), (x1, y1) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


def _distance_to_segments(point: np.ndarray, seg: np.ndarray) -> float:
    a, b = seg[:, :2], seg[:, 2:]
    ab = b - a
    s = np.clip(np.sum((point - a) * ab, -1) / np.sum(ab * ab, -1), 0.0, 1.0)
    return float(np.min(np.hypot(*(point - (a + s[:, None] * ab)).T)))


def obstacle_gap(spec, point: np.ndarray) -> float:
    """The distance from `point` to the obstacle at rest (negative inside a disc or polygon)."""
    if spec.kind == "circle":
        return float(np.hypot(*(point - np.asarray(spec.center)))) - spec.radius
    d = _distance_to_segments(point, _segments(spec))
    if spec.kind == "polygon" and _inside_polygon(point, np.asarray(spec.points)):
        return -d
    return d


def uses_geometry(scn: Scenario) -> bool:
    """Whether the scenario has bodies to keep apart: obstacles, a radius or a filter."""
    return (
        bool(scn.obstacles)
        or scn.safety is not None
        or any(r.radius is not None for r in scn.robots)
    )


def robot_radius(scn: Scenario, robot) -> float:
    """A robot's body radius: its own, else its half track width R (the wheels' reach; of a
    random R, the largest value it can take, or its mean)."""
    if robot.radius is not None:
        return float(robot.radius)
    own = robot.params.R
    half_track = own if own is not None else scn.robot_params.R
    if isinstance(half_track, int | float):
        return float(half_track)
    for bound in ("high", "mean", "nominal"):
        value = getattr(half_track, bound, None)
        if value is not None:
            return float(value)
    return 0.0


def safety_problems(scn: Scenario, parent: dict[int, int]) -> list[tuple[str, str]]:
    """Robots that start overlapping each other or an obstacle, and [safety] keys that do not
    fit the fleet (a robot that is not a follower, a body the filter cannot steer)."""
    if not uses_geometry(scn):
        return []
    problems: list[tuple[str, str]] = []
    radius = [robot_radius(scn, r) for r in scn.robots]
    where = [np.asarray(r.pose[:2], np.float64) for r in scn.robots]
    for i in range(len(scn.robots)):
        for j in range(i + 1, len(scn.robots)):
            gap = float(np.hypot(*(where[i] - where[j]))) - radius[i] - radius[j]
            if gap < 0.0:
                a, b = scn.robots[i], scn.robots[j]
                problems.append((f"robots[{j}].pose", f"robot {b.id} starts overlapping robot "
                                 f"{a.id} (centres {gap + radius[i] + radius[j]:.3g} m apart, "
                                 f"radii {radius[i]:g} + {radius[j]:g} m)"))  # fmt: skip
    for k, spec in enumerate(scn.obstacles):
        label = f"obstacle {k}" + (f" ({spec.name})" if spec.name else "")
        for i, robot in enumerate(scn.robots):
            gap = obstacle_gap(spec, where[i]) - radius[i]
            if gap < 0.0:
                problems.append((f"obstacles[{k}]", f"robot {robot.id} starts inside {label} "
                                 f"(its body of radius {radius[i]:g} m reaches "
                                 f"{-gap:.3g} m into it)"))  # fmt: skip
    table = scn.safety
    if table is not None:
        for k, rid in enumerate(table.robots or []):
            if rid not in parent:
                problems.append(
                    (
                        f"safety.robots[{k}]",
                        f"robot {rid} is not a follower (the "
                        "filter acts between a follower's controller and its body)",
                    )
                )
        for rid in _filtered_ids(scn, parent):
            plant = scn._plant_or_none(rid)  # None: reported by the plant's own checks
            if plant is None:
                continue
            kind = _registry.plants.get(plant.kind)
            impl = None if kind is None else kind.implementation
            if impl is not None and (impl.input != "torque" or getattr(impl, "stepping", "rates")
                                     != "rates"):  # fmt: skip
                problems.append(("safety", f"robot {rid}'s body ({plant.kind!r}) is not one "
                                 "the filter can steer: it filters wheel torques of a body "
                                 "with eq. (3)'s dynamics (plant kind 'torque')"))  # fmt: skip
        if scn.fleet is not None:
            problems.append(("safety", "`phalanx fleet` runs no safety filter yet: remove "
                             "[safety] or run the scenario with `phalanx run`"))  # fmt: skip
    return problems


def _filtered_ids(scn: Scenario, parent: dict[int, int]) -> list[int]:
    table = scn.safety
    if table is None:
        return []
    return [rid for rid in (table.robots if table.robots is not None else parent) if rid in parent]


def _motion(spec: MotionSpec | None, t_final: float) -> Motion | None:
    from ._build import build_signal

    if spec is None or (not spec.x and not spec.y):
        return None
    return Motion(
        x=SignalSum(tuple(build_signal(s, t_final) for s in spec.x)),
        y=SignalSum(tuple(build_signal(s, t_final) for s in spec.y)),
    )


def obstacles_of(scn: Scenario) -> Obstacles | None:
    if not scn.obstacles:
        return None
    discs, disc_owner, segments, segment_owner = [], [], [], []
    for k, spec in enumerate(scn.obstacles):
        if spec.kind == "circle":
            discs.append([*spec.center, spec.radius])
            disc_owner.append(k)
        else:
            seg = _segments(spec)
            segments.extend(seg.tolist())
            segment_owner.extend([k] * len(seg))
    return Obstacles(
        discs=jnp.asarray(np.asarray(discs, np.float64).reshape(-1, 3)),
        segments=jnp.asarray(np.asarray(segments, np.float64).reshape(-1, 4)),
        disc_owner=tuple(disc_owner),
        segment_owner=tuple(segment_owner),
        count=len(scn.obstacles),
        motions=tuple(_motion(s.motion, scn.sim.t_final) for s in scn.obstacles),
    )


def safety_of(scn: Scenario, ids: tuple[int, ...], followers: tuple[int, ...],
              parent: dict[int, int], sensor_offsets: list[float]) -> Safety | None:  # fmt: skip
    """The engine's Safety of a resolved scenario (None: no obstacles, radii or filter)."""
    if not uses_geometry(scn):
        return None
    by_id = {r.id: r for r in scn.robots}
    radius = [robot_radius(scn, by_id[rid]) for rid in ids]
    table = scn.safety
    chosen = set(_filtered_ids(scn, parent))
    follower_ids = [ids[k] for k in followers]
    filt = None
    if table is not None:
        kind = _registry.safety_filters.get(table.kind)
        assert kind is not None  # validated
        filt = kind.build(table)
    look = [table.look_ahead if table is not None and table.look_ahead is not None else d
            for d in sensor_offsets]  # fmt: skip
    reach = table.sensing_range if table is not None and table.sensing_range else math.inf
    return Safety(
        radius=jnp.asarray(np.asarray(radius, np.float64)),
        obstacles=obstacles_of(scn),
        filter=filt,
        filtered=tuple(rid in chosen for rid in follower_ids),
        look_ahead=jnp.asarray(np.asarray(look, np.float64)),
        sensing_range=jnp.asarray(np.full(len(follower_ids), reach, np.float64)),
    )
