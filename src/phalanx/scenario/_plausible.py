"""Values that validate but are most likely in another unit than the key's: milliseconds given
as seconds, degrees as radians, grams as kilograms, a period as a rate.

Every key has a valid range (scenario/_types.py), wide enough for any robot; within it some
values still cannot be what was meant for a wheeled mobile robot. Those are warned about
(`ScenarioWarning`, naming the key, the value and the likely intent); a value with which the run
cannot mean anything is refused with the other problems of the scenario.
ScenarioWarning lives in phalanx/_warnings.py, which the command line imports at no cost.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator
from fractions import Fraction
from typing import TYPE_CHECKING, Any

from .._warnings import ScenarioWarning, caller_stacklevel

if TYPE_CHECKING:
    from ._schema import Scenario

LONG_DELAY = 1.0  # [s] beyond it a network delay is most likely meant in ms
FULL_TURN = 2 * math.pi  # [rad] beyond it an angle of the formation is most likely in degrees
HEAVY_BODY = 1000.0  # [kg] a body heavier than a small car is most likely meant in grams
HEAVY_WHEEL = 100.0  # [kg]
SLOW_RATE = 1.0  # [Hz] below it a rate is most likely a period


def _pi_fraction(rad: float) -> str:
    """` = pi/4` if `rad` is a simple multiple of pi, else ""."""
    f = Fraction(rad / math.pi).limit_denominator(12)
    if f == 0 or abs(float(f) * math.pi - rad) > 1e-9:
        return ""
    num = "" if abs(f.numerator) == 1 else str(abs(f.numerator))
    sign = "-" if f < 0 else ""
    return f" = {sign}{num}pi" + ("" if f.denominator == 1 else f"/{f.denominator}")


def _delays(scn: Scenario) -> Iterator[tuple[str, float]]:
    net = scn.network
    if net is None:
        return
    for name in ("delay", "jitter"):
        if getattr(net, name) is not None:
            yield f"network.{name}", getattr(net, name)
        for k, link in enumerate(net.links):
            if getattr(link, name) is not None:
                yield f"network.links[{k}].{name}", getattr(link, name)


def _reference_angles(key: str, ref: Any) -> Iterator[tuple[str, float]]:
    """A reference value: a number, one transition or a list of them (schema.reference)."""
    if ref is None:
        return
    if isinstance(ref, int | float):
        yield key, float(ref)
        return
    for k, tr in enumerate(ref if isinstance(ref, list) else [ref]):
        where = f"{key}[{k}]" if isinstance(ref, list) else key
        yield f"{where}.from", tr.from_
        yield f"{where}.to", tr.to


def _angles(scn: Scenario) -> Iterator[tuple[str, float]]:
    yield from _reference_angles("formation.psi_d", scn.formation.psi_d)
    for k, edge in enumerate(scn.formation.edges):
        yield from _reference_angles(f"formation.edges[{k}].psi_d", edge.psi_d)


def _masses(scn: Scenario) -> Iterator[tuple[str, float, float]]:
    """(key, mass, the heaviest plausible) of every fixed mass (a distribution is left alone)."""
    tables: list[tuple[str, Any]] = [("robot_params", scn.robot_params)]
    tables += [(f"robots[{k}].params", r.params) for k, r in enumerate(scn.robots)]
    for where, table in tables:
        for name, heaviest in (("m_b", HEAVY_BODY), ("m_w", HEAVY_WHEEL)):
            value = getattr(table, name, None)
            if isinstance(value, int | float):
                yield f"{where}.{name}", float(value), heaviest


def implausible(scn: Scenario) -> list[tuple[str, str]]:
    """(key, "value: why, and the likely intent") of every value that is most likely in another
    unit. Pure: the caller decides how to say it (`warn_implausible`)."""
    out = []
    for key, delay in _delays(scn):
        if delay > LONG_DELAY:
            intent = f"did you mean {delay:g} ms = {delay / 1000:g} s?"
            out.append((key, f"{delay:g} s is a long network delay; {intent}"))
    for key, angle in _angles(scn):
        if abs(angle) > FULL_TURN:
            rad = math.radians(angle)
            intent = f"did you mean {angle:g} degrees = {rad:.4g} rad{_pi_fraction(rad)}?"
            out.append((key, f"{angle:g} rad is more than a full turn; {intent}"))
    for key, mass, heaviest in _masses(scn):
        if mass > heaviest:
            intent = f"did you mean {mass:g} g = {mass / 1000:g} kg?"
            out.append((key, f"{mass:g} kg is over the {heaviest:g} kg of any mobile robot's "
                             f"part; {intent}"))  # fmt: skip
    for key in ("sample_rate", "control_rate"):
        rate = getattr(scn.sim, key)
        if rate is not None and rate < SLOW_RATE:
            intent = f"did you mean {1 / rate:g} Hz (a rate, not a period)?"
            out.append((f"sim.{key}", f"{rate:g} Hz is one sample every {1 / rate:g} s; {intent}"))
    return out


def meaningless(scn: Scenario) -> list[tuple[str, str]]:
    """(key, why) of the values with which the run cannot mean anything: a network delay at
    least as long as the run delivers no packet before it ends."""
    out = []
    for key, delay in _delays(scn):
        if key.endswith(".delay") and delay >= scn.sim.t_final:
            run = f"the run's {scn.sim.t_final:g} s (sim.t_final)"
            intent = f"did you mean {delay:g} ms = {delay / 1000:g} s?"
            out.append((key, f"{delay:g} s is at least {run}: no packet would arrive before "
                             f"the run ends; {intent}"))  # fmt: skip
    return out


def warn_implausible(scn: Scenario, source: str) -> None:
    """Each `implausible` value as a ScenarioWarning "SOURCE: KEY = ...: why"."""
    for key, why in implausible(scn):
        warnings.warn(f"{source}: {key}: {why}", ScenarioWarning, stacklevel=caller_stacklevel())
