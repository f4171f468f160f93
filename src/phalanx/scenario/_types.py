"""Validated value types shared by the scenario schema and the controller specs.

Besides "finite" and "positive", every physical quantity has a valid range (`Range`, kept in
the type's metadata so that tests and docs can list it): a value outside it is either no
physical robot or formation (a 1e-320 m track width, a 1e308 kg body) or beyond what float64
integration can resolve (a 1e-12 s filter time over an 80 s run). docs/scenario-format.md
gives each range with its reason.
"""

from __future__ import annotations

import math
import re
import sys
from typing import Annotated, NamedTuple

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


SMALLEST_NORMAL = sys.float_info.min  # 2.2e-308: closer to 0, a float is subnormal


def _finite(x: float) -> float:
    """Finite and not subnormal: a subnormal number is no physical quantity, loses its precision
    in every product, and as a time step or width makes the solver crawl (or hang)."""
    if not math.isfinite(x):
        raise ValueError("must be a finite number")
    if 0.0 < abs(x) < SMALLEST_NORMAL:
        raise ValueError(
            f"{x!r} is a subnormal number (closer to 0 than {SMALLEST_NORMAL:.3g}): "
            "write 0 or a number in the key's valid range"
        )
    return x


Finite = Annotated[float, Field(allow_inf_nan=True), AfterValidator(_finite)]
Positive = Annotated[Finite, Field(gt=0)]
NonNegative = Annotated[Finite, Field(ge=0)]
Angle = Annotated[Finite, BeforeValidator(_angle)]
Time = Annotated[float, Field(allow_inf_nan=True)]  # window edges may be +-inf


class Range(NamedTuple):
    """The valid range [low, high] of a quantity, in `unit`; a validator and the metadata that
    names it (`within`)."""

    low: float
    high: float
    unit: str = ""

    def check(self, x):
        if not self.low <= x <= self.high:
            unit = f" {self.unit}" if self.unit else ""
            raise ValueError(f"must be between {self.low:g} and {self.high:g}{unit} (got {x!r})")
        return x


def within(low: float, high: float, unit: str = "", base=Finite):
    """`base` (a float type) limited to [low, high]; a value of `base`'s own checks (> 0, say)
    fails with their message first."""
    limit = Range(low, high, unit)
    return Annotated[base, AfterValidator(limit.check), limit]


def range_of(annotation) -> Range | None:
    """The Range of a type built by `within` (None: no range)."""
    for meta in getattr(annotation, "__metadata__", ()):
        if isinstance(meta, Range):
            return meta
    return None


# The quantities of the schema and their ranges (docs/scenario-format.md, "Valid ranges").
# Times: 1 ns resolves against 1e3 s of simulated time in float64 (eps 2.2e-16); 1e12 s (about
# 31,700 years) is far beyond any run the pre-run cost estimate admits (sim/_cost.py).
Duration = within(1e-9, 1e12, "s", Positive)  # t_final, dt, filter times, pulse widths, periods
Instant = within(-1e12, 1e12, "s")  # a finite point in time (a step's start, a transition)
Rate = within(1e-12, 1e9, "Hz", Positive)  # sample_rate, a random signal's cutoff
Frequency = within(0.0, 1e9, "Hz", NonNegative)  # of a sinusoid (0: a constant)
AngularFrequency = within(0.0, 2e9 * math.pi, "rad/s", NonNegative)
Length = within(1e-6, 1e6, "m", Positive)  # a robot's geometry, distances of the formation
LengthOrZero = within(0.0, 1e6, "m", NonNegative)
Mass = within(1e-6, 1e9, "kg", Positive)
Inertia = within(1e-12, 1e12, "kg m^2", Positive)
InertiaOrZero = within(0.0, 1e12, "kg m^2", NonNegative)
Damping = within(0.0, 1e12, "N m s", NonNegative)
DurationOrZero = within(0.0, 1e12, "s", NonNegative)  # a filter time constant, 0: no filter
Gain = within(1e-9, 1e9, "", Positive)  # controller gains, rates, leakages, widths, eps
Fraction = within(1e-6, 10.0, "", Positive)  # a relative width (the projection's tolerance)
GainOrZero = within(0.0, 1e9, "", NonNegative)
Speed = within(1e-9, 1e9, "", Positive)  # m/s or rad/s: limits, a waypoint route's speed
Bound = within(1e-12, 1e12, "", Positive)  # a random signal's bound, in its field's unit
RelativeTolerance = within(1e-14, 1.0, "", Positive)  # below ~50 eps: round-off, not error
AbsoluteTolerance = within(1e-20, 1e3, "", Positive)
PositionLimit = within(1e-6, 1e12, "m", Positive)
Probability = within(0.0, 1.0, "", NonNegative)  # a packet-loss rate
TorqueLimit = within(1e-9, 1e9, "N m", Positive)
Latency = within(0.0, 1e3, "s", NonNegative)  # a network delay, its jitter, a control offset
Position = within(-1e12, 1e12, "m")  # a point of a route (the position guard is at most 1e12)

ID_MAX = 2**31 - 1  # a robot id is a 32-bit integer in result files
RobotId = Annotated[int, Field(ge=0, le=ID_MAX)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, validate_default=True)
