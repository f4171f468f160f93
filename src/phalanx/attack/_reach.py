"""What the attacker controls: the channels (a link's transmitted field) and a time window.

A channel is (transmitter, receiver, field) as a scenario's [[attacks]] entry is: receiver None
means every link of the transmitter (one false message broadcast to all its followers), a
receiver one link. The default reach is the links of the scenario's own attacks.
"""

from __future__ import annotations

import dataclasses
import math

from .._errors import AttackError
from ..network._attacks import FIELDS
from ..scenario._schema import Scenario


@dataclasses.dataclass(frozen=True)
class Channel:
    transmitter: int
    receiver: int | None  # None: every follower of `transmitter`
    field: str  # one of network._attacks.FIELDS

    @property
    def label(self) -> str:
        link = f"{self.transmitter}->{'*' if self.receiver is None else self.receiver}"
        return f"{link} {self.field}"


@dataclasses.dataclass(frozen=True)
class Reach:
    channels: tuple[Channel, ...]
    t_start: float  # the attack window [t_start, t_end)
    t_end: float

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


Link = tuple[int, int | None]


def parse_links(text: str) -> tuple[Link, ...]:
    """`0,2->4`: every link of transmitter 0, and the link 2 -> 4."""
    links: list[Link] = []
    for item in (part.strip() for part in text.split(",")):
        if not item:
            continue
        try:
            if "->" in item:
                a, b = item.split("->")
                links.append((int(a), int(b)))
            else:
                links.append((int(item), None))
        except ValueError:
            raise AttackError(
                f"links: {item!r} is not a transmitter (`0`) or a link (`2->4`)"
            ) from None
    if not links:
        raise AttackError("links: no link given (e.g. `0,2->4`)")
    return tuple(dict.fromkeys(links))


def scenario_links(scn: Scenario) -> tuple[Link, ...]:
    """The distinct links of the scenario's own attacks, in file order."""
    return tuple(dict.fromkeys((a.transmitter, a.receiver) for a in scn.attacks))


def make_reach(
    scn: Scenario,
    fields: tuple[str, ...],
    links: tuple[Link, ...] | str | None = None,
    window: tuple[float, float] | None = None,
) -> Reach:
    """The channels links x fields, checked against the scenario's formation, and the window
    (default: the whole run)."""
    if isinstance(links, str):
        links = parse_links(links)
    if links is None:
        links = scenario_links(scn)
        if not links:
            raise AttackError(
                f"{scn.name}: the scenario has no attacked link; name the attacker's links "
                "(--links, e.g. `0,2->4`)"
            )
    edges = {(e.leader, e.follower) for e in scn.formation.edges}
    transmitters = {lead for lead, _ in edges}
    for tx, rx in links:
        if rx is None and tx not in transmitters:
            raise AttackError(f"links: robot {tx} transmits to no follower in {scn.name}")
        if rx is not None and (tx, rx) not in edges:
            raise AttackError(f"links: no link {tx} -> {rx} in the formation of {scn.name}")
    for field in fields:
        if field not in FIELDS:
            raise AttackError(f"budget: unknown field {field!r} (one of {', '.join(FIELDS)})")
    t_final = scn.sim.t_final
    t0, t1 = (0.0, t_final) if window is None else (float(window[0]), float(window[1]))
    if not (math.isfinite(t0) and math.isfinite(t1) and 0.0 <= t0 < t1 <= t_final):
        raise AttackError(
            f"window: [{t0:g}, {t1:g}] s must satisfy 0 <= start < end <= sim.t_final "
            f"({t_final:g} s)"
        )
    channels = tuple(Channel(tx, rx, f) for tx, rx in links for f in fields)
    return Reach(channels, t0, t1)
