"""phalanx's own detector kinds (detect/_detectors.py) and their scenario options: the
[detector] table's `kind` (docs/detection.md)."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from .. import _registry
from ..detect._detectors import ChiSquared, Cusum, WindowedChiSquared
from ._types import Strict, within

Window = Annotated[int, Field(ge=1, le=100_000)]


class ChiSquaredSpec(Strict):
    """The chi-squared detector: s_k = g_k."""


class WindowedChiSquaredSpec(Strict):
    """The windowed chi-squared detector: s_k = the sum of g over the last `window` samples."""

    window: Window = 10


class CusumSpec(Strict):
    """CUSUM: s_k = max(0, s_{k-1} + g_k - drift), reset after an alarm."""

    drift: within(1e-9, 1e9, "") = 4.0  # type: ignore[valid-type]


for _kind, _impl, _spec in (
    ("chi2", ChiSquared, ChiSquaredSpec),
    ("windowed-chi2", WindowedChiSquared, WindowedChiSquaredSpec),
    ("cusum", Cusum, CusumSpec),
):
    _registry.detectors.register(_kind, _impl, _spec, origin="phalanx")
