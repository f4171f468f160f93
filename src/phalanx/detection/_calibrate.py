"""`phalanx calibrate`: a detector's threshold for a stated false-alarm rate, from the
scenario's attack-free runs (docs/detection.md).

1. The scenario without any attack is run once per seed (`runs` seeds: sensor noise, packet
   loss and jitter differ), every follower's g_k recorded at each of its samples.
2. The detector is replayed over those streams (the loop's own update, detect.replay) and
   the threshold is set by bisection to the smallest value at which the alarms per hour of
   follower operation are at most the target. An alarm is a sample at which the alarm rises
   (the statistic crosses the threshold).
3. The file records the threshold, the alarms it gives on the calibration runs with their
   exact Poisson 95 % interval, the follower-hours, and g's mean and the residual's
   covariance (what a test checks fresh runs against).

A target below what the runs can measure (fewer than 3 expected alarms) is refused, with the
runs it would take: a threshold above every sample says nothing about the rate.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import _registry
from .._errors import DetectionError
from ..detect import Detector, replay
from ..scenario._calibration import RESIDUAL_KEYS
from ..scenario._schema import Scenario
from ._streams import Streams, expected_hours, recording, run_streams

MIN_EXPECTED_ALARMS = 3.0
_UNITS = {"s": 3600.0, "min": 60.0, "h": 1.0, "day": 1.0 / 24.0}


def per_hour(rate: str | float) -> float:
    """A false-alarm rate as alarms per hour: a number (per hour) or "N/s", "N/min", "N/h",
    "N/day"."""
    if isinstance(rate, int | float):
        value = float(rate)
    else:
        m = re.fullmatch(r"\s*([0-9.eE+-]+)\s*(?:/\s*(s|min|h|day))?\s*", str(rate))
        if m is None:
            raise DetectionError(
                f"false-alarm rate {rate!r}: write a number per hour or N/s, N/min, N/h, N/day"
            )
        try:
            value = float(m.group(1)) * _UNITS[m.group(2) or "h"]
        except ValueError:
            raise DetectionError(
                f"false-alarm rate {rate!r}: {m.group(1)!r} is no number"
            ) from None
    if not (math.isfinite(value) and value > 0):
        raise DetectionError(f"false-alarm rate {rate!r}: must be a positive number")
    return value


@dataclasses.dataclass(frozen=True)
class Calibration:
    """A detector's calibrated threshold and what it was measured on."""

    scenario: str
    detector: str
    options: dict[str, Any]  # the detector's own keys
    residual: dict[str, Any]  # the residual's keys
    false_alarms_per_hour: float  # the target
    threshold: float
    alarms: int  # on the calibration runs, at the threshold
    hours: float  # follower-hours of the calibration runs
    interval: tuple[float, float]  # 95 % interval of the rate there [1/h]
    runs: int
    first_seed: int
    last_seed: int
    nis_mean: float
    residual_mean: list[float]
    residual_covariance: list[list[float]]

    @property
    def rate(self) -> float:
        """The alarms per hour measured at the threshold."""
        return self.alarms / self.hours

    def table(self) -> dict[str, Any]:
        """The [calibration] table of the file."""
        out = dataclasses.asdict(self)
        out["interval"] = list(self.interval)
        out["measured_false_alarms_per_hour"] = self.rate
        return out

    def write(self, path: str | Path, command: str | None = None) -> Path:
        """The calibration file; `command`: what made it (a comment at its head)."""
        import tomli_w

        from ..io._atomic import write_text

        made = command or (
            f"phalanx calibrate {self.scenario} --detector {self.detector} "
            f"--false-alarms {self.false_alarms_per_hour:g}/h --runs {self.runs}"
        )
        head = f'# {made}\n# name this file in a scenario: [detector] calibration = "<this file>"\n'
        return write_text(path, head + tomli_w.dumps({"calibration": self.table()}))


def build_detector(kind: str, options: dict[str, Any], threshold: float = 1.0) -> Detector:
    """The detector of kind `kind` with its scenario options (validated as a [detector]
    table's)."""
    import difflib

    import pydantic

    entry = _registry.detectors.get(kind)
    if entry is None:
        names = _registry.detectors.names()
        close = difflib.get_close_matches(kind, names, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise DetectionError(
            f"detector {kind!r}: unknown kind; {hint}expected one of {', '.join(names)}"
        )
    try:
        table = entry.table.model_validate({"kind": kind, "threshold": 1.0, **options})
    except pydantic.ValidationError as exc:
        first = exc.errors()[0]
        key = ".".join(str(p) for p in first["loc"]) or "?"
        why = "unknown key" if first["type"] == "extra_forbidden" else first["msg"]
        raise DetectionError(
            f"detector {kind!r}: option {key} = {first.get('input')!r}: {why}"
        ) from None
    with jax.enable_x64(True):
        return entry.build(table, jnp.asarray(float(threshold), jnp.float64))


def alarm_onsets(alarm: np.ndarray) -> np.ndarray:
    """(..., K) bool: the samples at which the alarm rises."""
    alarm = np.asarray(alarm, bool)
    previous = np.concatenate([np.zeros_like(alarm[..., :1]), alarm[..., :-1]], -1)
    return alarm & ~previous


@eqx.filter_jit
def _replay_at(detector: Detector, threshold, g):
    return replay(dataclasses.replace(detector, threshold=threshold), g)


def _replayer(detector: Detector) -> Callable[[float, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """(threshold, g) -> (statistic, alarm), one compiled program for every threshold."""

    def call(threshold: float, g: np.ndarray):
        with jax.enable_x64(True):
            stat, alarm = _replay_at(detector, jnp.asarray(threshold, jnp.float64), jnp.asarray(g))
            return np.asarray(stat), np.asarray(alarm)

    return call


def count_alarms(detector: Detector, g: np.ndarray, threshold: float) -> int:
    """Alarm onsets of `detector` at `threshold` over streams g (..., K) (NaN: not run)."""
    _, alarm = _replayer(detector)(threshold, np.nan_to_num(g, nan=0.0))
    return int(alarm_onsets(alarm & np.isfinite(g)).sum())


def threshold_for(detector: Detector, g: np.ndarray, hours: float, target: float,
                  ) -> tuple[float, int]:  # fmt: skip
    """The smallest threshold (to 1e-6 relative) above which the alarms per hour over g stay
    at most `target`, and the alarms there.

    The alarms are not monotone in the threshold all the way down: far below, the statistic
    stays above the threshold and one long alarm rises once. So the search comes down from a
    threshold without alarms in steps of 10 % until the alarms exceed the target, then
    bisects that last step."""
    call = _replayer(detector)
    valid = np.isfinite(g)
    g0 = np.nan_to_num(g, nan=0.0)

    def alarms(h: float) -> int:
        return int(alarm_onsets(call(h, g0)[1] & valid).sum())

    allowed = math.floor(target * hours + 1e-9)
    hi = max(float(np.nanmax(g0)), 1.0)
    while alarms(hi) > 0:  # a statistic that sums g can exceed every single g
        hi *= 4.0
    lo = hi
    while alarms(lo) <= allowed:
        hi, lo = lo, lo * 0.9
        if lo < 1e-12:  # even a threshold of ~0 meets the target: the smallest there is
            return hi, alarms(hi)
    for _ in range(80):
        if hi / lo - 1.0 < 1e-6:
            break
        mid = math.sqrt(lo * hi)
        if alarms(mid) > allowed:
            lo = mid
        else:
            hi = mid
    return hi, alarms(hi)


def poisson_interval(count: int, hours: float, level: float = 0.95) -> tuple[float, float]:
    """Exact (Garwood) interval of a Poisson rate from `count` events in `hours`."""
    from scipy.stats import chi2

    a = 1.0 - level
    low = 0.0 if count == 0 else chi2.ppf(a / 2, 2 * count) / 2
    high = chi2.ppf(1 - a / 2, 2 * count + 2) / 2
    return float(low / hours), float(high / hours)


def attack_free(scn: Scenario) -> Scenario:
    """`scn` with no attack of any kind (false data, replay, denial of service)."""
    return scn.replace({"attacks": []})


def calibrate(
    scenario: Scenario,
    detector: str,
    false_alarms: str | float = "1/h",
    *,
    runs: int = 100,
    options: dict[str, Any] | None = None,
    first_seed: int = 1,
    progress: bool | Callable[[int], None] = False,
    streams: Streams | None = None,
) -> Calibration:
    """The threshold of `detector` (a kind, with its `options`) that gives `false_alarms` per
    hour of follower operation on `scenario`'s attack-free runs (seeds first_seed, ...,
    first_seed + runs - 1). The residual's keys are the scenario's [detector] table's (or
    their defaults). `streams`: reuse recorded attack-free streams instead of running."""
    options = dict(options or {})
    residual_keys = {k: options.pop(k) for k in list(options) if k in RESIDUAL_KEYS}
    if streams is not None and residual_keys:
        raise DetectionError(
            f"{', '.join(residual_keys)}: recorded streams hold the residual of the keys they "
            "were recorded with; record new ones with these keys instead"
        )
    if scenario.detector is not None:
        base = scenario.detector.model_dump()
        residual_keys = {**{k: base[k] for k in RESIDUAL_KEYS}, **residual_keys}
    target = per_hour(false_alarms)
    det = build_detector(detector, {**options, **residual_keys})
    own = det_options(detector, options)
    if streams is None:
        if runs < 1:
            raise DetectionError(f"--runs {runs}: at least one run")
        check_measurable(target, expected_hours(scenario, runs), runs)
        scn = recording(attack_free(scenario), {"kind": "chi2", "threshold": 1e12,
                                                **residual_keys})  # fmt: skip
        seeds = list(range(first_seed, first_seed + runs))
        from .._progress import count_bars

        step = (lambda what, k, n: progress(k)) if callable(progress) else progress
        with count_bars(step) as on_step:
            streams = run_streams(scn, seeds, lambda k: on_step("calibration runs", k, runs))
    hours = streams.hours
    check_measurable(target, hours, len(streams.seeds))  # runs that stopped early count less
    threshold, alarms = threshold_for(det, streams.nis, hours, target)
    valid = np.isfinite(streams.nis)
    r = streams.residual[valid]
    resolved = _resolved_residual(streams.residual_keys)
    return Calibration(
        scenario=scenario.name,
        detector=detector,
        options=own,
        residual=resolved,
        false_alarms_per_hour=target,
        threshold=float(threshold),
        alarms=alarms,
        hours=hours,
        interval=poisson_interval(alarms, hours),
        runs=len(streams.seeds),
        first_seed=streams.seeds[0],
        last_seed=streams.seeds[-1],
        nis_mean=float(np.nanmean(streams.nis)),
        residual_mean=[float(x) for x in r.mean(0)],
        residual_covariance=np.cov(r.T).tolist(),
    )


def check_measurable(target: float, hours: float, runs: int) -> None:
    """Refuse a rate that `hours` follower-hours (of `runs` runs) cannot measure: fewer than
    MIN_EXPECTED_ALARMS alarms expected."""
    if target * hours >= MIN_EXPECTED_ALARMS:
        return
    if hours <= 0.0:
        raise DetectionError(f"the {runs} runs recorded no follower sample (each stopped at once)")
    need = math.ceil(MIN_EXPECTED_ALARMS / target / (hours / runs))
    raise DetectionError(
        f"{target:g} false alarms per hour cannot be measured on {hours:.3g} follower-hours "
        f"({runs} runs): at least {MIN_EXPECTED_ALARMS:g} alarms are expected for a rate to be "
        f"calibrated; use --runs {need} or more, or a higher rate"
    )


def det_options(kind: str, options: dict[str, Any]) -> dict[str, Any]:
    """The detector kind's own options with their defaults filled in (what the file records)."""
    entry = _registry.detectors.get(kind)
    assert entry is not None  # built before
    table = entry.table.model_validate({"kind": kind, "threshold": 1.0, **options})
    from ..scenario._calibration import detector_options

    return detector_options(table)


def _resolved_residual(given: dict[str, Any]) -> dict[str, Any]:
    from ..scenario._kinds import DetectorTable

    fields = DetectorTable.model_fields
    return {k: given.get(k, fields[k].default) for k in RESIDUAL_KEYS}
