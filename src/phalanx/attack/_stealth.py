"""The worst attack that an on-board detector does not see (`phalanx attack --stealthy KIND`,
docs/detection.md): the objective maximised while the detector's statistic s_k stays below its
threshold tau at every sample of every follower.

The constraint enters the loss as an exterior penalty on the statistic's excess over a margin,

    loss = -J + weight * sum_{k, f} max(0, s_kf / tau - (1 - margin))^2,

differentiated through the sampled-data engine with the rest of the loop (the detector runs
in the follower's control step, detect/). A penalty, not an augmented Lagrangian: the
constraint is one per sample and follower (thousands), most of them inactive, and a
multiplier per sample would be state that Adam's restarts and the checkpoint would have to
carry; the margin keeps the optimiser's iterate off the threshold, where a penalty alone
would sit on it.

The optimiser's value says nothing certain about alarms: the found attack is replayed by
simulation (as `phalanx run` replays attack.toml), and if any follower alarms the attack is
scaled down (its signals' gain) by bisection to a fraction that raises none, within 2^-10 of
one that alarms (the alarms need not be monotone in the scale: the bracket is what is known). The
result records the alarms of the replay (zero, or the reason there is no undetected attack:
the attack-free run of this seed already alarms).
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import jax.numpy as jnp
import numpy as np
from jax import Array

from .._errors import AttackError
from ..scenario._schema import Scenario

BISECTIONS = 10  # the scale of an attack that alarmed, to 2^-10


@dataclasses.dataclass(frozen=True)
class Stealth:
    """The stealth constraint as the loss sees it (hashable: a static argument)."""

    detector: str
    threshold: float
    margin: float = 0.1  # the optimiser keeps s below (1 - margin) tau
    weight: float = 100.0

    def penalty(self, statistic: Array) -> Array:
        excess = jnp.maximum(0.0, statistic / self.threshold - (1.0 - self.margin))
        return self.weight * jnp.sum(excess * excess)


def stealthy_scenario(scn: Scenario, spec: str | dict[str, Any]) -> Scenario:
    """`scn` with the detector the attack must evade ([detector] of `spec`: a kind, which the
    scenario's own [detector] must be of, or a [detector] table, whose detector and residual
    keys default to its calibration file's) and every control sample
    recorded (sim.sample_rate = sim.control_rate, so that the constraint sees each sample).
    A calibration file's threshold is written in as a number: the attack.toml it ends in then
    holds without the file."""
    from ..scenario._calibration import calibrated_threshold, calibration_path, read_calibration

    if scn.sim.control_rate is None:
        raise AttackError(
            f"{scn.name}: --stealthy: an on-board detector runs on the sampled loop; set "
            "sim.control_rate (Hz)"
        )
    if isinstance(spec, str):
        own = scn.detector
        if own is None or own.kind != spec:
            raise AttackError(
                f"--stealthy {spec}: {scn.name} has no [detector] of kind {spec!r}; give its "
                "calibration file (--calibration FILE, of `phalanx calibrate`) or a "
                "--threshold"
            )
        table = own.model_dump(exclude_none=True)
    else:  # a calibration file's detector options and residual keys, unless given
        table = dict(spec)
        if "calibration" in table and "threshold" not in table:
            probe = scn.replace({"detector": {"kind": table.get("kind"), "threshold": 1.0}})
            assert probe.detector is not None
            path = calibration_path(probe.detector.model_copy(update=table), scn._source)
            cal = read_calibration(path, scn._source)
            table = {**cal["options"], **cal["residual"], **table, "calibration": str(path)}
    with_detector = scn.replace({"detector": table})
    assert with_detector.detector is not None
    threshold = calibrated_threshold(with_detector.detector, scn._source)
    table = {k: v for k, v in table.items() if k != "calibration"} | {"threshold": threshold}
    return scn.replace({"detector": table, "sim.sample_rate": scn.sim.control_rate})


def alarms_of(ds) -> int:
    """The alarms the followers raised in a result (0 without a detector)."""
    if "alarm" not in ds:
        return 0
    return int(np.nansum(ds.alarm.values > 0))


def scaled_tables(tables: list[dict], scale: float) -> list[dict]:
    """Attack signal tables whose output is `scale` times theirs (a spline's gain, a multisine's
    amplitudes)."""
    out = copy.deepcopy(tables)
    for t in out:
        if t["kind"] == "spline":
            t["gain"] = t.get("gain", 1.0) * scale
        elif t["kind"] == "multisine":
            t["amplitudes"] = [a * scale for a in t["amplitudes"]]
        else:  # pragma: no cover - the bases write only these
            raise AssertionError(t["kind"])
    return out


@dataclasses.dataclass(frozen=True)
class StealthCheck:
    """What the replay of a stealthy attack found."""

    alarms: int  # of the replayed attack (0 unless none is undetected)
    scale: float  # the fraction of the optimiser's attack that is replayed
    alarms_unscaled: int  # of the optimiser's attack as it was found
    note: str | None = None
    alarming_scale: float | None = None  # the least scale tried that alarmed (the bracket)


def undetected(problem, z: np.ndarray, description: str):
    """The found attack z as a scenario that raises no alarm when replayed: (scenario, value,
    dataset, failure, StealthCheck)."""
    tables = [problem.basis.table(s) for s in problem.signals(z)]

    def replay(scale: float):
        scn = problem.scenario_of_tables(scaled_tables(tables, scale))
        scn = scn.replace({"description": description})
        value, ds, failure = problem.replay(scn)
        return scn, value, ds, failure, alarms_of(ds)

    first = replay(1.0)
    if first[4] == 0:
        return (*first[:4], StealthCheck(0, 1.0, 0))
    clean = replay(0.0)
    if clean[4] > 0:
        note = (
            f"the attack-free run of this seed raises {clean[4]} alarm(s): no attack is "
            "undetected here (calibrate to fewer false alarms, or another sim.seed)"
        )
        return (*first[:4], StealthCheck(first[4], 1.0, first[4], note))
    lo, best = 0.0, clean
    hi = 1.0
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        trial = replay(mid)
        if trial[4] == 0:
            lo, best = mid, trial
        else:
            hi = mid
    note = f"scaled to {lo:.4g} of the optimiser's attack, which raised {first[4]} alarm(s)"
    return (*best[:4], StealthCheck(0, lo, first[4], note, hi))
