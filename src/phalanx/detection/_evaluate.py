"""`phalanx detect`: how well each detector sees each kind of attack (docs/detection.md).

For a scenario and a list of detector kinds:

1. Attack-free Monte Carlo (seeds 1..runs): each detector is calibrated to the stated false
   alarms per hour (detection/_calibrate.py) on the same streams.
2. Per attack kind, a Monte Carlo of `attack_runs` runs (their own seeds) with that attack on
   every link of the root leader, from `onset` on: a bias, a ramp, sinusoids at 0.1, 1, 2.3
   and 5 Hz, pulses, a replay, and optionally the attacks of a scenario file (the worst case
   `phalanx attack` wrote).
3. Per detector and attack, at the calibrated threshold: the detection probability (runs in
   which some follower alarms at a sample in [onset, onset + window]), the detection delay
   (its first alarm at or after the onset, minus the onset; over the runs that detect), and
   the false alarms per hour before the onset (alarm rises).
4. The ROC per attack: over a grid of 96 thresholds (1/100 to 100 times the calibrated one,
   denser within a factor 4 of it), that detection probability against the
   probability of an alarm in the same window of an attack-free run; its area (AUC).

A run alarms when any of its followers does (the fleet alarms). False alarms per hour count the
alarm's rises (a detector whose statistic stays above its threshold raises one alarm).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import xarray as xr
from jax import Array

from .._errors import DetectionError
from .._progress import count_bars
from ..detect import Detector, replay
from ..scenario._calibration import RESIDUAL_KEYS
from ..scenario._schema import Scenario
from ._calibrate import (
    Calibration,
    alarm_onsets,
    attack_free,
    build_detector,
    calibrate,
    check_measurable,
    per_hour,
)
from ._streams import Streams, expected_hours, recording, run_streams

ATTACK_KINDS = ("bias", "ramp", "sine-0.1", "sine-1", "sine-2.3", "sine-5", "pulses", "replay")
ROC_POINTS = 96


def attack_tables(kind: str, transmitter: int, onset: float, amplitude: float) -> list[dict]:
    """The [[attacks]] of one evaluated kind: false data of `amplitude` (m/s on v, rad/s on
    omega) on everything `transmitter` sends, from `onset` on; or a replay of its packets
    sent 2 s earlier."""
    if kind == "replay":
        return [{"kind": "replay", "transmitter": transmitter, "start": onset, "end": 1e12,
                 "lag": 2.0}]  # fmt: skip
    if kind == "bias":
        signal: dict[str, Any] = {"kind": "constant", "value": amplitude, "start": onset}
    elif kind == "ramp":
        signal = {"kind": "ramp", "slope": amplitude / 10.0, "start": onset}  # A after 10 s
    elif kind == "pulses":
        signal = {"kind": "pulse_train", "amplitude": amplitude, "period": 2.0, "width": 0.2,
                  "start": onset}  # fmt: skip
    elif kind.startswith("sine-"):
        try:
            f = float(kind.removeprefix("sine-"))
        except ValueError:
            f = math.nan
        if not (math.isfinite(f) and f > 0.0):
            raise DetectionError(f"attack kind {kind!r}: sine-F with F a frequency in Hz > 0")
        signal = {"kind": "sine", "amplitude": amplitude, "frequency": f, "start": onset}
    else:
        raise DetectionError(
            f"attack kind {kind!r}: expected one of {', '.join(ATTACK_KINDS)} or file:PATH"
        )
    return [{"transmitter": transmitter, "field": field, "signal": signal}
            for field in ("v", "omega")]  # fmt: skip


def _file_attacks(path: str) -> tuple[list[dict], float]:
    """The [[attacks]] of a scenario file (an attack.toml of `phalanx attack`) and their onset:
    the earliest start of its signals (0 if they act from the start)."""
    from ..scenario._load import load_scenario

    other = load_scenario(path)
    tables = [a.model_dump(mode="python", exclude_none=True) for a in other.attacks]
    if not tables:
        raise DetectionError(f"--attacks file:{path}: the file has no [[attacks]]")
    starts = []
    for a in other.attacks:
        start = getattr(getattr(a, "signal", None), "start", getattr(a, "start", 0.0))
        starts.append(max(0.0, float(start)) if math.isfinite(start) else 0.0)
    return tables, min(starts)


@dataclasses.dataclass(frozen=True)
class DetectionStudy:
    """What `evaluate` measured; `dataset` holds it with labelled dims."""

    scenario: str
    calibrations: dict[str, Calibration]
    dataset: xr.Dataset  # dims (detector, attack) and (detector, attack, point)

    def table(self):
        """One row per detector and attack (a pandas DataFrame)."""
        ds = self.dataset
        cols = ["probability", "delay_median", "delay_mean", "false_alarms_before", "auc"]
        return ds[cols].to_dataframe().reset_index()


@eqx.filter_jit
def _hits(detector: Detector, thresholds: Array, g: Array, mask: Array) -> Array:
    valid = jnp.isfinite(g)  # a run that stopped early: no alarm after it stopped
    g = jnp.nan_to_num(g, nan=0.0)

    def one(th):
        det = dataclasses.replace(detector, threshold=th)
        _, alarm = replay(det, g)  # (R, F, K)
        return jnp.any(alarm & mask & valid, axis=(1, 2))

    return jax.lax.map(one, thresholds)


def _window_hits(detector: Detector, thresholds: np.ndarray, g: np.ndarray, lo: int, hi: int,
                 ) -> np.ndarray:  # fmt: skip
    """(H, R) bool: for each threshold, the runs in which some follower alarms at a sample in
    [lo, hi)."""
    mask = np.zeros(g.shape[-1], bool)
    mask[lo:hi] = True
    with jax.enable_x64(True):
        hits = _hits(detector, jnp.asarray(thresholds, jnp.float64), jnp.asarray(g),
                     jnp.asarray(mask))  # fmt: skip
        return np.asarray(hits)


def _first_rise(detector: Detector, g: np.ndarray, start: int) -> tuple[np.ndarray, int]:
    """(R,) the first sample index >= start at which some follower alarms (-1: none), and the
    alarm onsets (rises) before `start`."""
    with jax.enable_x64(True):
        _, alarm = replay(detector, jnp.asarray(np.nan_to_num(g, nan=0.0)))
    alarm = np.asarray(alarm) & np.isfinite(g)
    rises = alarm_onsets(alarm[:, :, :start]).sum()
    after = alarm.any(axis=1)[:, start:]  # (R, K - start)
    first = np.where(after.any(1), after.argmax(1) + start, -1)
    return first, int(rises)


def evaluate(
    scenario: Scenario,
    detectors: Sequence[str] = ("chi2", "windowed-chi2", "cusum"),
    *,
    false_alarms: str | float = "1/h",
    attacks: Sequence[str] = ATTACK_KINDS,
    amplitude: float = 0.1,
    onset: float | None = None,
    window: float = 10.0,
    runs: int = 100,
    attack_runs: int = 20,
    options: dict[str, dict[str, Any]] | None = None,
    progress: bool | Callable[[str, int, int], None] = False,
) -> DetectionStudy:
    """Calibrate each of `detectors` to `false_alarms` per hour on `runs` attack-free runs,
    then measure each against each of `attacks` (kinds of ATTACK_KINDS, or "file:PATH") over
    `attack_runs` runs. `options`: per detector kind, its own keys ({"cusum": {"drift": 3}})."""
    options = options or {}
    if not detectors:
        raise DetectionError("--detectors: name at least one detector kind")
    for what, names in (("--detectors", detectors), ("--attacks", attacks)):
        twice = sorted({n for n in names if list(names).count(n) > 1})
        if twice:
            raise DetectionError(f"{what}: {', '.join(twice)} named twice")
    if not attacks:
        raise DetectionError("--attacks: name at least one attack kind")
    for what, n in (("--runs", runs), ("--attack-runs", attack_runs)):
        if n < 1:
            raise DetectionError(f"{what} {n}: at least one run")
    for kind, own in options.items():
        residual = sorted(set(own) & set(RESIDUAL_KEYS))
        if residual:
            raise DetectionError(
                f"--option {kind}.{residual[0]}: the residual's keys are the scenario's, shared "
                "by every detector; set them in its [detector] table"
            )
    target = per_hour(false_alarms)
    t_final = float(scenario.sim.t_final)
    onset = t_final / 4.0 if onset is None else float(onset)
    if not 0.0 <= onset < t_final:
        raise DetectionError(f"--onset {onset:g}: must be in [0, t_final = {t_final:g}) s")
    if not window > 0.0:
        raise DetectionError(f"--window {window:g}: must be positive")
    built = {k: build_detector(k, options.get(k, {})) for k in detectors}
    plans: list[tuple[str, list[dict], float]] = []
    root = scenario.leader.robot
    for kind in attacks:
        if kind.startswith("file:"):
            tables, start = _file_attacks(kind.removeprefix("file:"))
            if start >= t_final:
                raise DetectionError(f"--attacks {kind}: its attacks start at {start:g} s, at or "
                                     f"after t_final = {t_final:g} s")  # fmt: skip
            plans.append((kind, tables, start))
        else:
            plans.append((kind, attack_tables(kind, root, onset, amplitude), onset))
    check_measurable(target, expected_hours(scenario, runs), runs)
    measured: dict[str, Streams] = {}
    with count_bars(progress) as on_step:
        clean = run_streams(recording(attack_free(scenario)), list(range(1, runs + 1)),
                            _steps(on_step, "attack-free runs", runs))  # fmt: skip
        for a, (name, tables, _start) in enumerate(plans):
            scn = recording(scenario.replace({"attacks": tables}))
            seeds = list(range(1_000_000 * (a + 1), 1_000_000 * (a + 1) + attack_runs))
            measured[name] = run_streams(scn, seeds, _steps(on_step, name, attack_runs))
    calibrations = {
        k: calibrate(scenario, k, target, options=options.get(k, {}), streams=clean)
        for k in detectors
    }
    rate = clean.control_rate
    shape = (len(detectors), len(plans))
    out = {n: np.full(shape, np.nan) for n in
           ("probability", "delay_median", "delay_mean", "false_alarms_before", "auc")}  # fmt: skip
    roc_fa = np.full((*shape, ROC_POINTS), np.nan)
    roc_pd = np.full((*shape, ROC_POINTS), np.nan)
    clean_hits: dict[tuple[str, int, int], np.ndarray] = {}
    for d, kind in enumerate(detectors):
        cal = calibrations[kind]
        with jax.enable_x64(True):  # the calibrated threshold to the last bit
            at = dataclasses.replace(built[kind], threshold=jnp.float64(cal.threshold))
        grid = _threshold_grid(cal.threshold)
        for a, (name, _tables, start) in enumerate(plans):
            s = measured[name]
            k0 = int(np.searchsorted(s.time, start - 1e-9))
            k1 = int(np.searchsorted(s.time, start + window + 1e-9))
            first, before = _first_rise(at, s.nis, k0)
            hit = (first >= 0) & (first < k1)
            delays = (s.time[first[hit]] - start) if hit.any() else np.zeros(0)
            out["probability"][d, a] = hit.mean()
            if delays.size:
                out["delay_median"][d, a] = float(np.median(delays))
                out["delay_mean"][d, a] = float(np.mean(delays))
            before_hours = len(s.seeds) * s.nis.shape[1] * k0 / rate / 3600.0
            out["false_alarms_before"][d, a] = before / before_hours if before_hours else np.nan
            c0 = int(np.searchsorted(clean.time, start - 1e-9))
            c1 = int(np.searchsorted(clean.time, start + window + 1e-9))
            if (kind, c0, c1) not in clean_hits:  # attacks of one onset share the clean window
                clean_hits[kind, c0, c1] = _window_hits(built[kind], grid, clean.nis, c0, c1)
            p_fa = clean_hits[kind, c0, c1].mean(1)
            p_d = _window_hits(built[kind], grid, s.nis, k0, k1).mean(1)
            roc_fa[d, a], roc_pd[d, a] = p_fa, p_d
            out["auc"][d, a] = auc(p_fa, p_d)
    coords = {"detector": list(detectors), "attack": [p[0] for p in plans]}
    ds = xr.Dataset(
        {
            "probability": (("detector", "attack"), out["probability"],
                            {"long_name": f"detection probability within {window:g} s",
                             "units": "1"}),
            "delay_median": (("detector", "attack"), out["delay_median"],
                             {"long_name": "median detection delay", "units": "s"}),
            "delay_mean": (("detector", "attack"), out["delay_mean"],
                           {"long_name": "mean detection delay", "units": "s"}),
            "false_alarms_before": (("detector", "attack"), out["false_alarms_before"],
                                    {"long_name": "false alarms before the onset",
                                     "units": "1/h"}),
            "auc": (("detector", "attack"), out["auc"],
                    {"long_name": "area under the ROC curve", "units": "1"}),
            "roc_false_alarm": (("detector", "attack", "point"), roc_fa,
                                {"long_name": f"P(alarm within {window:g} s), no attack",
                                 "units": "1"}),
            "roc_detection": (("detector", "attack", "point"), roc_pd,
                              {"long_name": f"P(alarm within {window:g} s of the onset)",
                               "units": "1"}),
            "threshold": (("detector",), [calibrations[k].threshold for k in detectors],
                          {"long_name": "calibrated threshold", "units": "1"}),
            "calibrated_rate": (("detector",), [calibrations[k].rate for k in detectors],
                                {"long_name": "false alarms per hour at the threshold, "
                                              "calibration runs", "units": "1/h"}),
        },
        coords=coords,
        attrs={"scenario": scenario.name, "false_alarms_per_hour": target,
               "amplitude": amplitude, "onset": onset, "window": window, "runs": runs,
               "attack_runs": attack_runs,
               "onsets": ",".join(f"{p[0]}={p[2]:g}" for p in plans)},
    )  # fmt: skip
    return DetectionStudy(scenario.name, calibrations, ds)


def _threshold_grid(calibrated: float) -> np.ndarray:
    """ROC thresholds: 32 log-spaced from 1/100 to 100 times the calibrated one (enough to run
    from every window alarming to none), 63 more from 1/4 to 4 times it (where the curve
    bends), and the calibrated one."""
    wide = np.geomspace(calibrated / 100.0, calibrated * 100.0, 32)
    dense = np.geomspace(calibrated / 4.0, calibrated * 4.0, ROC_POINTS - 33)
    return np.sort(np.concatenate([wide, dense, [calibrated]]))


def auc(p_fa: np.ndarray, p_d: np.ndarray) -> float:
    """Area under the ROC through (0, 0) and (1, 1) (trapezoid over increasing false alarm)."""
    x = np.concatenate([[0.0], np.asarray(p_fa, float), [1.0]])
    y = np.concatenate([[0.0], np.asarray(p_d, float), [1.0]])
    order = np.lexsort((y, x))
    x, y = x[order], y[order]
    return float(np.sum(np.diff(x) * (y[1:] + y[:-1]) / 2.0))


def _steps(on_step: Callable[[str, int, int], None], what: str, n: int) -> Callable[[int], None]:
    """run_streams' callback (run k) as a step of the bar `what` of n."""
    return lambda k: on_step(what, k, n)


def write_study(study: DetectionStudy, out: Path, command: str | None = None) -> list[Path]:
    """detection.nc, detection.csv, a calibration file per detector, roc.png; `command`: what
    made them (recorded in the dataset and the calibration files)."""
    from ..io._atomic import atomic_path, write_text

    out.mkdir(parents=True, exist_ok=True)
    written = []
    ds = study.dataset.assign_attrs(command=command) if command else study.dataset
    with atomic_path(out / "detection.nc") as tmp:
        ds.to_netcdf(tmp, engine="h5netcdf")
    written.append(out / "detection.nc")
    written.append(write_text(out / "detection.csv", study.table().to_csv(index=False)))
    for kind, cal in study.calibrations.items():
        written.append(cal.write(out / f"calibration-{kind}.toml", command))
    written.append(roc_figure(study.dataset, out / "roc.png"))
    return written


def roc_figure(ds: xr.Dataset, path: Path) -> Path:
    """One panel per attack: each detector's ROC, its AUC in the legend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    attacks = list(ds.attack.values)
    cols = min(4, len(attacks))
    rows = math.ceil(len(attacks) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.0 * rows), squeeze=False,
                             sharex=True, sharey=True)  # fmt: skip
    for i, name in enumerate(attacks):
        ax = axes[i // cols][i % cols]
        for det in ds.detector.values:
            sel = ds.sel(detector=det, attack=name)
            x, y = sel.roc_false_alarm.values, sel.roc_detection.values
            order = np.lexsort((y, x))  # along the curve: ties in x in increasing y
            ax.plot(x[order], y[order], marker=".", ms=3,
                    label=f"{det} (AUC {float(sel.auc):.2f})")  # fmt: skip
        ax.plot([0, 1], [0, 1], color="0.7", lw=0.8, ls=":")
        ax.set_title(str(name), fontsize=9)
        ax.legend(fontsize=6, loc="lower right")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.02)
    for j in range(len(attacks), rows * cols):
        axes[j // cols][j % cols].axis("off")
    for ax in axes[-1]:
        ax.set_xlabel(f"P(false alarm within {ds.attrs['window']:g} s)")
    for row in axes:
        row[0].set_ylabel("P(detection)")
    fig.tight_layout()
    from ..io._atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=130)
    plt.close(fig)
    return path
