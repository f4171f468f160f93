"""What calibration and evaluation measure: each follower's normalised residual g_k at every
one of its samples, over a Monte Carlo of runs that differ in their seed (sensor noise, packet
loss, jitter), with or without an attack.

A run records each follower's last sample at every output time; with the output rate set to
the control rate every sample is recorded exactly once, so a detector replayed over the
recorded g (detect.replay) is the detector of the loop, sample for sample (a test checks it).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from .._errors import Problem, ScenarioError
from ..scenario._calibration import RESIDUAL_KEYS
from ..scenario._schema import Scenario

NO_ALARM = 1e12  # the threshold of a run that only records g: the detector never alarms


@dataclasses.dataclass(frozen=True)
class Streams:
    """g and the residual of every follower over a Monte Carlo (numpy)."""

    time: np.ndarray  # (T,) [s]
    followers: tuple[int, ...]  # robot ids, the F axis
    seeds: tuple[int, ...]  # the R axis
    nis: np.ndarray  # (R, F, T) g_k
    residual: np.ndarray  # (R, F, T, 3)
    failed: np.ndarray  # (R,) bool: the run stopped early (its samples after that are NaN)
    control_rate: float
    residual_keys: dict  # the residual filter's keys the streams were recorded with

    @property
    def hours(self) -> float:
        """Follower-hours of operation in the streams (samples of runs that did not fail)."""
        valid = np.isfinite(self.nis)
        return float(valid.sum()) / self.control_rate / 3600.0


def recording(scn: Scenario, detector: dict | None = None) -> Scenario:
    """`scn` set to record every sample of g: output rate = control rate, a detector that never
    alarms unless `detector` (a [detector] table) is given."""
    if scn.sim.control_rate is None:
        raise ScenarioError(scn._source, [Problem(
            "sim.control_rate", "detection runs on the sampled loop: set sim.control_rate (Hz)"
        )])  # fmt: skip
    table = detector
    if table is None:
        base = scn.detector.model_dump() if scn.detector is not None else {"kind": "chi2"}
        residual = {k: base[k] for k in RESIDUAL_KEYS if k in base}
        table = {"kind": "chi2", "threshold": NO_ALARM, **residual}
    return scn.replace({"sim.sample_rate": scn.sim.control_rate, "detector": table})


def run_streams(scn: Scenario, seeds: Sequence[int],
                on_run: Callable[[int], None] | None = None) -> Streams:  # fmt: skip
    """Run `scn` (already `recording`) once per seed; g and the residual of every follower. A
    run that a guard stops (an attack that breaks the formation) keeps its samples up to there
    (NaN after) and is marked failed; its follower-hours end there."""
    from .._errors import SimulationError
    from .._simulation import simulate
    from ..sim._simulate import sample_times

    nis, residual, failed = [], [], []
    time = sample_times(float(scn.sim.t_final), float(scn.sim.sample_rate))
    followers = None
    for k, seed in enumerate(seeds):
        try:
            ds = simulate(scn.replace({"sim.seed": int(seed)}))
        except SimulationError as exc:
            ds = exc.dataset
        f = ds.sel(robot=ds.robot[ds.leader >= 0])
        if followers is None:
            followers = tuple(int(r) for r in f.robot.values)
        g = f.nis.transpose("robot", "time").values
        r = np.stack([f[f"residual_{c}"].transpose("robot", "time").values
                      for c in ("x", "y", "theta")], -1)  # fmt: skip
        n = len(time)
        nis.append(_pad(g, n))
        residual.append(_pad(r, n))
        failed.append(ds.attrs.get("status") == "failed" or g.shape[1] < n)
        if on_run is not None:
            on_run(k)
    assert followers is not None  # at least one seed
    rate = float(scn.sim.control_rate or 0.0)  # recording() refuses a continuous controller
    assert scn.detector is not None  # recording() set it
    keys = {k: getattr(scn.detector, k) for k in RESIDUAL_KEYS}
    return Streams(np.asarray(time), followers, tuple(int(s) for s in seeds), np.stack(nis),
                   np.stack(residual), np.asarray(failed), rate, keys)  # fmt: skip


def expected_hours(scn: Scenario, runs: int) -> float:
    """The follower-hours `runs` runs of `scn` give if none stops early."""
    return runs * len(scn.formation.edges) * float(scn.sim.t_final) / 3600.0


def _pad(a: np.ndarray, n: int) -> np.ndarray:
    """A stream of a run that stopped early, padded with NaN to the full length."""
    if a.shape[1] == n:
        return a
    pad = np.full((a.shape[0], n - a.shape[1], *a.shape[2:]), np.nan)
    return np.concatenate([a, pad], axis=1)
