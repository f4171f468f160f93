"""phalanx's own safety filter kinds (safety/_filter.py) and their scenario options: the
[safety] table's `kind` (docs/safety.md)."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from .. import _registry
from ..safety._filter import BarrierFilter
from ._types import Strict, within

BarrierGain = within(1e-3, 1e3, "1/s")


class BarrierSpec(Strict):
    """High-order control barrier functions at the point ahead, one exact planar QP per
    follower: h'' + (k1 + k2) h' + k1 k2 h >= 0 for every barrier h."""

    k1: BarrierGain = 4.0  # type: ignore[valid-type]
    k2: BarrierGain = 4.0  # type: ignore[valid-type]
    margin: within(0.0, 1e3, "m") = 0.05  # type: ignore[valid-type]
    rows: Annotated[int, Field(ge=1, le=16)] = 6
    turn_preference: within(1e-3, 1e3, "") = 10.0  # type: ignore[valid-type]


_registry.safety_filters.register("barrier", BarrierFilter, BarrierSpec, origin="phalanx")
