"""Scenario tables chosen by their `kind` key: controllers, plants, signals.

A field annotated with one of the abstract tables below (`ControllerTable`, `PlantTable`,
`SignalTable`) accepts a table whose `kind` names any registered kind (phalanx/_registry.py),
looked up when the scenario is validated, so kinds registered after import (a user's own, or an
installed plug-in's) validate exactly like phalanx's own: unknown keys, wrong types and
unknown kinds are all reported with their key paths and a "did you mean".

Errors inside a table carry the kind in their location, as pydantic's tagged unions do
(`controller.secure.k1`), so that scenario/_load.py can name the allowed keys of that kind; the
tag is dropped when the location is shown.
"""

from __future__ import annotations

import difflib
import math
from typing import Annotated, Any, ClassVar

import pydantic
from pydantic import Field, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError
from pydantic_core import ValidationError as CoreValidationError

from .. import _registry
from ._types import Positive, Strict, Time, within


class KindTable(Strict):
    """A table with a `kind`; the abstract tables dispatch to the registered kind's model."""

    kind: str
    registry: ClassVar[_registry.Registry | None] = None  # set on the abstract tables only

    @model_validator(mode="wrap")
    @classmethod
    def _dispatch(cls, value: Any, handler):
        registry = cls.__dict__.get("registry")
        if registry is None:  # a concrete kind's own model
            return handler(value)
        if isinstance(value, pydantic.BaseModel) and isinstance(value, KindTable):
            value = value.model_dump(by_alias=True)
        if not isinstance(value, dict):
            raise PydanticCustomError("kind_table_type", "expected a table with a `kind` key")
        name = value.get("kind")
        if name is None:
            names = ", ".join(registry.names())
            raise PydanticCustomError(
                "kind_missing", "missing key 'kind' (one of: {names})", {"names": names}
            )
        kind = registry.get(name) if isinstance(name, str) else None
        if kind is None:
            names = registry.names()
            close = difflib.get_close_matches(str(name), names, n=1, cutoff=0.6)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise PydanticCustomError(
                "kind_unknown",
                "unknown kind {name}{hint}; expected one of {names}",
                {
                    "name": repr(name),
                    "hint": hint,
                    "names": ", ".join(repr(n) for n in names),
                },
            )
        try:
            return kind.table.model_validate(value)
        except pydantic.ValidationError as exc:
            errors: list[InitErrorDetails] = []
            for err in exc.errors(include_url=False):
                line: InitErrorDetails = {
                    "type": err["type"],
                    "loc": (name, *err["loc"]),
                    "input": err["input"],
                }
                if "ctx" in err:
                    line["ctx"] = err["ctx"]
                errors.append(line)
            raise CoreValidationError.from_exception_data(exc.title, errors) from None


class ControllerTable(KindTable):
    """A follower controller (phalanx.register_controller)."""

    registry: ClassVar[_registry.Registry | None] = _registry.controllers


class PlantTable(KindTable):
    """A robot body (phalanx.register_plant)."""

    registry: ClassVar[_registry.Registry | None] = _registry.plants


class SignalTable(KindTable):
    """A scalar signal of time (phalanx.register_signal), zero outside its window
    [start, end): every kind has these two keys."""

    registry: ClassVar[_registry.Registry | None] = _registry.signals
    start: Annotated[Time, Field(description="window start [s]")] = -math.inf
    end: Annotated[Time, Field(description="window end [s]")] = math.inf

    @model_validator(mode="after")
    def _window(self):
        if math.isnan(self.start) or math.isnan(self.end):
            raise ValueError("start and end must be numbers")
        if not self.start < self.end:
            raise ValueError(f"start ({self.start}) must be before end ({self.end})")
        return self


class DetectorTable(KindTable):
    """The on-board attack detector of every follower (phalanx.register_detector,
    docs/detection.md): the kind's own options plus the residual's and the threshold, given as
    a number or as the file `phalanx calibrate` wrote."""

    registry: ClassVar[_registry.Registry | None] = _registry.detectors
    threshold: Annotated[
        within(1e-12, 1e12, "", Positive) | None,  # type: ignore[valid-type]
        Field(description="alarm when the statistic exceeds it"),
    ] = None
    calibration: Annotated[
        str | None, Field(description="a calibration file of `phalanx calibrate`")
    ] = None
    process_noise: Annotated[
        within(1e-9, 1e3, "m/sqrt(s)", Positive),  # type: ignore[valid-type]
        Field(description="what the residual's kinematic model leaves out [m/sqrt(s)]"),
    ] = 0.01
    heading_noise: Annotated[
        within(1e-9, 10.0, "rad", Positive),  # type: ignore[valid-type]
        Field(description="tolerance of the received heading's consistency check [rad]"),
    ] = 1e-3
    floor: Annotated[
        within(1e-9, 1e3, "m", Positive),  # type: ignore[valid-type]
        Field(description="a floor on the position noise [m]"),
    ] = 1e-4

    @model_validator(mode="after")
    def _one_threshold(self):
        if type(self).__dict__.get("registry") is not None:
            return self  # the abstract table dispatches; the kind's own model checks
        if (self.threshold is None) == (self.calibration is None):
            raise ValueError(
                "give the detector's threshold: `threshold = <number>` or `calibration = "
                '"<file of phalanx calibrate>"` (one of them)'
            )
        return self


class SafetyTable(KindTable):
    """The safety filter between the followers' controllers and their bodies
    (phalanx.register_safety_filter, docs/safety.md): the kind's own options plus which
    followers it filters, where its point ahead is and the leader's sensing range."""

    registry: ClassVar[_registry.Registry | None] = _registry.safety_filters
    robots: Annotated[
        list[Annotated[int, Field(ge=0, le=2**31 - 1)]] | None,
        Field(description="the followers it filters (default: every follower)"),
    ] = None
    look_ahead: Annotated[
        within(1e-6, 1e6, "m", Positive) | None,  # type: ignore[valid-type]
        Field(
            description="distance of the barrier's point ahead of the axle (default: the "
            "follower's sensor offset d_j)"
        ),
    ] = None
    sensing_range: Annotated[
        within(1e-6, 1e6, "m", Positive) | None,  # type: ignore[valid-type]
        Field(
            description="keep the leader within this distance of the sensor (default: no "
            "such barrier)"
        ),
    ] = None


def kind_model(table_cls: type) -> bool:
    """Whether `table_cls` is one of the abstract tables (its members are the registered kinds)."""
    return isinstance(table_cls, type) and "registry" in table_cls.__dict__
