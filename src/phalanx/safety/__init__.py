"""Safe formations (docs/safety.md): the robots as discs among obstacles, their clearances, and
the safety filter between a follower's controller and its body: high-order control barrier
functions at a point ahead of the axle, one exact planar QP per follower."""

from ._barriers import PointAhead, point_ahead
from ._filter import BarrierFilter, Filtered, SafetyFilter, Scene
from ._obstacles import Clearance, Motion, Obstacles, clearance
from ._qp import QPSolution, solve_planar_qp
from ._setup import (
    FilterRecord,
    Safety,
    SafetyRecord,
    derivative,
    filter_record,
    filter_torques,
    safety_record,
    scene_of,
    unfiltered_record,
)

__all__ = [
    "BarrierFilter",
    "Clearance",
    "FilterRecord",
    "Filtered",
    "Motion",
    "Obstacles",
    "PointAhead",
    "QPSolution",
    "Safety",
    "SafetyFilter",
    "SafetyRecord",
    "Scene",
    "clearance",
    "derivative",
    "filter_record",
    "filter_torques",
    "point_ahead",
    "safety_record",
    "scene_of",
    "solve_planar_qp",
    "unfiltered_record",
]
