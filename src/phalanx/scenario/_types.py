"""Validated value types shared by the scenario schema and the controller specs."""

from __future__ import annotations

import math
import re
from typing import Annotated

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field

_PI_EXPR = re.compile(
    r"^\s*([+-]?)\s*(\d+(?:\.\d*)?|\.\d+)?\s*\*?\s*pi\s*(?:/\s*(\d+(?:\.\d*)?))?\s*$"
)


def _angle(value):
    """Accept numbers and strings like 'pi/4', '-pi', '3*pi/4', '0.5pi'."""
    if isinstance(value, str):
        m = _PI_EXPR.match(value)
        if not m:
            raise ValueError(f"expected a number or a multiple of pi such as 'pi/4', got {value!r}")
        sign = -1.0 if m.group(1) == "-" else 1.0
        factor = float(m.group(2)) if m.group(2) else 1.0
        divisor = float(m.group(3)) if m.group(3) else 1.0
        if divisor == 0.0:
            raise ValueError(f"division by zero in {value!r}")
        return sign * factor * math.pi / divisor
    return value


def _finite(x: float) -> float:
    if not math.isfinite(x):
        raise ValueError("must be a finite number")
    return x


Finite = Annotated[float, Field(allow_inf_nan=True), AfterValidator(_finite)]
Positive = Annotated[Finite, Field(gt=0)]
NonNegative = Annotated[Finite, Field(ge=0)]
Angle = Annotated[Finite, BeforeValidator(_angle)]
Time = Annotated[float, Field(allow_inf_nan=True)]  # window edges may be +-inf


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, validate_default=True)
