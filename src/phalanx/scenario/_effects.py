"""What a run models beyond the paper's ideal loop, in one line: the sensors, motors, network
and packet attacks in force, with their resolved numbers. `phalanx run` prints it and a result
keeps it (attrs["hardware"]), so that neither says less than the run did."""

from __future__ import annotations

from ._hardware import SENSOR_CHANNELS, DosAttackSpec, LinkOptions, ReplayAttackSpec
from ._schema import Scenario

UNITS = {"l": "m", "phi": "rad", "theta": "rad", "v": "m/s", "omega": "rad/s"}


def _robots(ids: list[int]) -> str:
    return f"robot{'s' if len(ids) > 1 else ''} {', '.join(map(str, ids))}"


def _grouped(values: dict[int, str]) -> str:
    """'A (robots 1, 2), B (robot 4)' of per-robot descriptions, equal ones together."""
    groups: dict[str, list[int]] = {}
    for rid, text in values.items():
        groups.setdefault(text, []).append(rid)
    if len(groups) == 1:
        return next(iter(groups))
    return ", ".join(f"{text} ({_robots(ids)})" for text, ids in groups.items())


def _per_follower(scn: Scenario, followers: list[int], key: str, describe) -> str | None:
    """`describe` of each follower's merged [sensors] or [actuators] table, equal ones grouped
    (None: no follower has anything to say)."""
    per: dict[int, str] = {}
    for rid in followers:
        spec = scn.hardware_for(rid, key)
        if spec is not None and (text := describe(spec)):
            per[rid] = text
    return _grouped(per) if per else None


def _sensors_text(spec) -> str:
    channels = list(zip(SENSOR_CHANNELS, spec.values("noise"), spec.values("quantum"), strict=True))
    noise = [f"{c} {n:g} {UNITS[c]}" for c, n, _ in channels if n]
    steps = [f"{c} {q:.3g} {UNITS[c]}" for c, _, q in channels if q]
    counts = spec.counts()
    phrases = [
        "noise " + ", ".join(noise) if noise else "",
        "quantised " + ", ".join(steps) if steps else "",
        f"encoders {counts} counts/rev" if counts else "",
    ]
    return "; ".join(p for p in phrases if p)


def _motors_text(spec) -> str:
    parts = []
    if spec.torque_limit is not None:
        parts.append(f"torque limit {spec.torque_limit:g} N m")
    if spec.motor_lag is not None:
        parts.append(f"lag {spec.motor_lag * 1e3:g} ms")
    return ", ".join(parts)


def _link_text(options: LinkOptions) -> str:
    parts = []
    if options.delay:
        parts.append(f"delay {options.delay * 1e3:g} ms")
    if options.jitter:
        parts.append(f"jitter {options.jitter * 1e3:g} ms")
    if options.loss is not None and options.loss.rate:
        burst = getattr(options.loss, "burst", None)
        shown = f", bursts of {burst:g}" if burst else ""
        parts.append(f"loss {100 * options.loss.rate:.3g} % ({options.loss.model}{shown})")
    if options.message_rate is not None:
        parts.append(f"packets at {options.message_rate:g} Hz")
    return ", ".join(parts)


def _network(scn: Scenario) -> str | None:
    net = scn.network
    if net is None:
        return None
    parts = []
    if text := _link_text(net):
        parts.append(text)
    for link in net.links:
        to = "every follower" if link.receiver is None else str(link.receiver)
        parts.append(f"{link.transmitter} -> {to}: {_link_text(link) or 'ideal'}")
    return f"network: {'; '.join(parts)}" if parts else None


def _packet_attacks(scn: Scenario) -> str | None:
    parts = []
    for a in scn.attacks:
        if not isinstance(a, DosAttackSpec | ReplayAttackSpec):
            continue
        to = "every follower" if a.receiver is None else str(a.receiver)
        what = "denial of service" if a.kind == "dos" else f"replay {a.lag:g} s old"
        parts.append(f"{what} on {a.transmitter} -> {to} in [{a.start:g}, {a.end:g}) s")
    return f"packet attacks: {', '.join(parts)}" if parts else None


def effects_in_force(scn: Scenario, followers: list[int]) -> list[str]:
    """One phrase per effect beyond the ideal loop (an empty list: none), in the order the
    loop meets them: sensors, network, packet attacks, motors, the controllers' phases."""
    # sensors, the network and packet attacks need sim.control_rate; motors act on either loop
    sensors = _per_follower(scn, followers, "sensors", _sensors_text)
    motors = _per_follower(scn, followers, "actuators", _motors_text)
    parts = [sensors and f"sensors: {sensors}", _network(scn), _packet_attacks(scn),
             motors and f"motors: {motors}"]  # fmt: skip
    offsets = [r.id for r in scn.robots if r.control_offset]
    if scn.sim.control_rate is not None and scn.sim.control_offsets == "staggered":
        parts.append("controllers staggered over the period")
    elif scn.sim.control_rate is not None and offsets:
        parts.append(f"own control offsets ({_robots(offsets)})")
    return [p for p in parts if p]
