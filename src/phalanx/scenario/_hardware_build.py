"""[sensors], [actuators], [network], the control rate and the packet attacks -> the engine's
Actuators and Hardware (sim/_step.py)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from .. import _registry
from ..detect import Detection, ResidualModel
from ..hardware._actuators import Actuators
from ..hardware._sensors import Encoders, Sensors
from ..network._channel import Network, Windows, no_windows
from ..sim import Hardware
from ._calibration import calibrated_threshold
from ._hardware import Bernoulli, LinkOptions
from ._schema import AttackSpec, Scenario

NOISE_STREAM = 0x5A3D  # folded into the seed: the hardware's noise is its own random stream


def _f64(values) -> jnp.ndarray:
    return jnp.asarray(np.asarray(values, dtype=np.float64))


def actuators_of(scn: Scenario, follower_ids: list[int]) -> Actuators | None:
    """Every follower's motors; None if no follower has a limit or a lag."""
    specs = [scn.hardware_for(rid, "actuators") for rid in follower_ids]
    if all(s is None or (s.torque_limit is None and s.motor_lag is None) for s in specs):
        return None
    limit = [math.inf if s is None or s.torque_limit is None else s.torque_limit for s in specs]
    lags = [math.nan if s is None or s.motor_lag is None else s.motor_lag for s in specs]
    lag = None if all(math.isnan(x) for x in lags) else _f64(lags)
    return Actuators(torque_limit=_f64(limit), lag=lag)


def _offsets(scn: Scenario, follower_ids: list[int]) -> tuple[float, ...]:
    """Each follower's phase within the control period: 0, or k/F of it (staggered), or its own."""
    assert scn.sim.control_rate is not None  # offsets exist in a sampled loop only
    period = 1.0 / scn.sim.control_rate
    n = len(follower_ids)
    own = {r.id: r.control_offset for r in scn.robots}
    out = []
    for s, rid in enumerate(follower_ids):
        base = s * period / n if scn.sim.control_offsets == "staggered" else 0.0
        given = own[rid]
        out.append(float(given) if given is not None else base)
    return tuple(out)


def _sensors(scn: Scenario, follower_ids: list[int], robots) -> Sensors | None:
    specs = [scn.hardware_for(rid, "sensors") for rid in follower_ids]
    if all(s is None for s in specs):
        return None
    noise = [[0.0] * 5 if s is None else s.values("noise") for s in specs]
    quantum = [[0.0] * 5 if s is None else s.values("quantum") for s in specs]
    counts = [0 if s is None or s.counts() is None else s.counts() for s in specs]
    if not (np.any(noise) or np.any(quantum) or any(counts)):
        return None  # exact sensors: the program of sensors left out, bit for bit
    encoders = None
    if any(counts):
        params = [_params(scn, r) for r in robots]
        encoders = Encoders(
            counts=jnp.asarray(np.asarray(counts, np.int64)),
            wheel_radius=_f64([p.r for p in params]),
            half_track=_f64([p.R for p in params]),
        )
    return Sensors(noise=_f64(noise), quantum=_f64(quantum), encoders=encoders)


def _params(scn: Scenario, robot):
    """The robot's physical parameters (resolved: plain numbers)."""
    own = {k: v for k, v in robot.params.model_dump().items() if v is not None}
    return scn.robot_params.model_copy(update=own)


def _link_options(scn: Scenario, rid: int, leader: int) -> LinkOptions:
    """The options of the link leader -> rid: [network], then the [[network.links]] naming it."""
    net = scn.network
    merged: dict = {}
    if net is not None:
        merged = net.model_dump(exclude_none=True, exclude={"links"})
        for link in net.links:
            if link.transmitter == leader and link.receiver in (None, rid):
                merged.update(link.model_dump(exclude_none=True,
                                              exclude={"transmitter", "receiver"}))  # fmt: skip
    return LinkOptions.model_validate(merged)


def _windows(scn: Scenario, kind: str, slot: dict[int, int], parent: dict[int, int]) -> Windows:
    rows = []
    for a in scn.attacks:
        if a.kind != kind or isinstance(a, AttackSpec):
            continue
        receivers = [a.receiver] if a.receiver is not None else [
            f for f, lead in parent.items() if lead == a.transmitter]  # fmt: skip
        for rid in receivers:
            rows.append((slot[rid], a.start, a.end, getattr(a, "lag", 0.0)))
    if not rows:
        return no_windows()
    link, start, end, lag = zip(*rows, strict=True)
    return Windows(jnp.asarray(np.asarray(link, np.int64)), _f64(start), _f64(end), _f64(lag))


def _network(scn: Scenario, follower_ids: list[int], parent: dict[int, int]) -> Network | None:
    packet_attacks = any(a.kind != "false-data" for a in scn.attacks)
    if scn.network is None and not packet_attacks:
        return None
    rate = scn.sim.control_rate
    assert rate is not None  # the schema asks for a control rate with a network
    slot = {rid: s for s, rid in enumerate(follower_ids)}
    opts = [_link_options(scn, rid, parent[rid]) for rid in follower_ids]
    every = [1 if o.message_rate is None else round(rate / o.message_rate) for o in opts]
    delay = [o.delay or 0.0 for o in opts]
    jitter = [o.jitter or 0.0 for o in opts]
    chains = [(o.loss or Bernoulli(model="bernoulli", rate=0.0)).chain() for o in opts]
    p_bad, p_good, loss_good, loss_bad = (list(c) for c in zip(*chains, strict=True))
    replay = _windows(scn, "replay", slot, parent)
    dos = _windows(scn, "dos", slot, parent)
    reach = [np.inf if o.range is None else o.range for o in opts]
    ranged = bool(np.any(np.isfinite(reach)))
    if (not packet_attacks and max(every) == 1 and not ranged
            and not np.any([delay, jitter, p_bad, loss_good])):  # fmt: skip
        return None  # every packet at once, none lost: the program of no network, bit for bit
    packet = 1.0 / rate * min(every)
    in_flight = int(np.ceil(max(d + j for d, j in zip(delay, jitter, strict=True)) / packet)) + 2
    longest_lag = float(np.max(np.asarray(replay.lag), initial=0.0))
    kept = int(np.ceil(longest_lag / packet)) + 2
    return Network(
        every=jnp.asarray(np.asarray(every, np.int64)),
        delay=_f64(delay),
        jitter=_f64(jitter),
        p_bad=_f64(p_bad),
        p_good=_f64(p_good),
        loss_good=_f64(loss_good),
        loss_bad=_f64(loss_bad),
        dos=dos,
        replay=replay,
        in_flight=_bucket(in_flight),
        kept=_bucket(kept),
        reach=_f64(reach) if ranged else None,
    )


def _bucket(slots: int) -> int:
    """A buffer size rounded up to a power of two: runs of other delays share the program."""
    return 1 << int(np.ceil(np.log2(max(slots, 2))))


def hardware_of(scn: Scenario, ids, followers, parent: dict[int, int]) -> Hardware | None:
    """The sampled loop's hardware; None for the continuous controller."""
    if scn.sim.control_rate is None:
        return None
    follower_ids = [ids[k] for k in followers]
    robots = [scn.robots[k] for k in followers]
    key = jax.random.fold_in(jax.random.PRNGKey(scn.sim.seed % 2**32), NOISE_STREAM)
    key = jax.random.fold_in(key, scn.sim.seed >> 32)
    return Hardware(
        offsets=_offsets(scn, follower_ids),
        sensors=_sensors(scn, follower_ids, robots),
        network=_network(scn, follower_ids, parent),
        key=key,
        control_rate=jnp.asarray(float(scn.sim.control_rate)),
        detection=_detection(scn, follower_ids),
    )


def _detection(scn: Scenario, follower_ids: list[int]) -> Detection | None:
    """[detector]: every follower's residual filter (its own sensors' noise) and the detector."""
    table = scn.detector
    if table is None:
        return None
    specs = [scn.hardware_for(rid, "sensors") for rid in follower_ids]
    n = len(follower_ids)
    noise = [[0.0] * 5 if s is None else s.values("noise") for s in specs]
    quantum = [[0.0] * 5 if s is None else s.values("quantum") for s in specs]
    encoders = [s is not None and s.counts() is not None for s in specs]
    residual = ResidualModel(
        noise=_f64(noise),
        quantum=_f64(quantum),
        encoders=jnp.asarray(encoders),
        process_noise=_f64([table.process_noise] * n),
        heading_noise=_f64([table.heading_noise] * n),
        floor=_f64([table.floor] * n),
    )
    kind = _registry.detectors.get(table.kind)
    assert kind is not None  # validated
    threshold = jnp.asarray(calibrated_threshold(table, scn._source), jnp.float64)
    return Detection(residual, kind.build(table, threshold))
