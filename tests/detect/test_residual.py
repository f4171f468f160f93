"""The residual and the calibration on paper-sine with the small-robot sensors, without attack
(detect/_residual.py, detection/_calibrate.py): statistical tests on fresh seeds against the
calibration, and the loop's own detector against its replay."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import phalanx as px
from phalanx.detect import Cusum, replay
from phalanx.detection import recording, run_streams
from phalanx.detection._calibrate import attack_free, build_detector, count_alarms

RUNS = 6
T_FINAL = 20.0


def onboard(**sim) -> px.Scenario:
    return px.load_scenario("paper-sine").replace(
        {"sim": {"t_final": T_FINAL, "control_rate": 100.0, **sim},
         "sensors": {"preset": "small-robot"}}
    )  # fmt: skip


@pytest.fixture(scope="module")
def streams():
    """Attack-free g and residual streams: calibration seeds 1..6, fresh seeds 101..106."""
    scn = recording(attack_free(onboard()))
    calibration = run_streams(scn, list(range(1, RUNS + 1)), None)
    fresh = run_streams(scn, list(range(101, 101 + RUNS)), None)
    return calibration, fresh


def _pooled(s, t0=1.0):
    """The residual's samples (N, 3) and g's (N,) after t0 (the filter's start-up)."""
    keep = s.time >= t0
    r = s.residual[:, :, keep].reshape(-1, 3)
    g = s.nis[:, :, keep].reshape(-1)
    ok = np.isfinite(g)
    return r[ok], g[ok]


def test_the_residual_is_zero_mean_without_attack(streams):
    _, fresh = streams
    r, _ = _pooled(fresh)
    mean, se = r.mean(0), r.std(0, ddof=1) / np.sqrt(len(r))
    # the samples are close to white (lag-1 autocorrelation of nu_x about -0.03): 4.5 standard
    # errors leave a false failure at 1e-5 per component
    assert np.all(np.abs(mean) < 4.5 * se), (mean, se)
    assert np.all(np.abs(mean[:2]) < 1e-3)  # [m], against a standard deviation of ~15 mm


def test_the_residual_has_the_calibrated_covariance(streams):
    calibration, fresh = streams
    cal = px.calibrate_detector(onboard(), "chi2", "300/h", streams=calibration)
    r, g = _pooled(fresh)
    want = np.asarray(cal.residual_covariance)[:2, :2]
    got = np.cov(r[:, :2].T)
    # a sample variance of n white samples has relative standard error sqrt(2 / n); the
    # calibration's is as uncertain: the difference's, sqrt(4 / n); 5 of them
    n = len(r)
    tol = 5.0 * np.sqrt(4.0 / n)
    np.testing.assert_allclose(np.diag(got), np.diag(want), rtol=tol)
    corr = lambda c: c[0, 1] / np.sqrt(c[0, 0] * c[1, 1])  # noqa: E731
    assert abs(corr(got) - corr(want)) < 5.0 * 2.0 / np.sqrt(n)
    # and g, the residual normalised by the filter's own covariance, has the calibration's
    # mean (chi-squared of 2 degrees of freedom would be 2; sd of a mean of n: 2 / sqrt(n))
    assert abs(g.mean() - cal.nis_mean) < 5.0 * 2.0 * np.sqrt(2.0 / n)
    assert 1.6 < g.mean() < 2.4


def test_chi_squared_false_alarms_on_fresh_runs_match_the_calibration(streams):
    calibration, fresh = streams
    cal = px.calibrate_detector(onboard(), "chi2", "300/h", streams=calibration)
    assert cal.alarms >= 20  # enough for an interval that says something
    assert cal.rate <= 300.0 and cal.interval[0] <= cal.rate <= cal.interval[1]
    alarms = count_alarms(build_detector("chi2", {}), fresh.nis, cal.threshold)
    rate = alarms / fresh.hours
    lo, hi = cal.interval
    assert lo <= rate <= hi, (alarms, fresh.hours, rate, cal.interval)


def test_cusum_calibration_reaches_its_target_from_below(streams):
    calibration, _ = streams
    cal = px.calibrate_detector(
        onboard(), "cusum", "200/h", streams=calibration, options={"drift": 3.0}
    )
    assert cal.options == {"drift": 3.0} and cal.detector == "cusum"
    assert cal.rate <= 200.0
    # the threshold is the smallest that meets the target: a little lower gives more alarms
    det = build_detector("cusum", {"drift": 3.0})
    more = count_alarms(det, calibration.nis, cal.threshold * 0.98)
    assert more > np.floor(200.0 * calibration.hours)


def test_the_loops_detector_equals_its_replay_over_the_recorded_stream():
    scn = attack_free(onboard(t_final=8.0, seed=3, sample_rate=100.0)).replace(
        {"detector": {"kind": "cusum", "threshold": 5.0, "drift": 2.0}}
    )
    ds = px.simulate(scn)
    followers = ds.robot.values[1:]
    g = ds.nis.sel(robot=followers).transpose("robot", "time").values
    started = np.cumsum(g > 0, axis=-1) > 0  # a follower's record is 0 before its first sample
    with jax.enable_x64(True):
        stat, alarm = replay(
            Cusum(threshold=jnp.float64(5.0), drift=jnp.float64(2.0)),
            jnp.asarray(g),
            jnp.asarray(started),
        )
    recorded = ds.detector_statistic.sel(robot=followers).transpose("robot", "time").values
    np.testing.assert_array_equal(np.asarray(stat), recorded)
    fired = ds.alarm.sel(robot=followers).transpose("robot", "time").values > 0
    np.testing.assert_array_equal(np.asarray(alarm), fired)
    assert fired.sum() >= 3  # the threshold is low enough for the comparison to mean something
    assert np.isnan(ds.nis.sel(robot=ds.robot.values[0])).all()  # the leader has none


def test_a_run_a_guard_stops_keeps_its_samples_and_is_marked_failed():
    # sim.max_speed below the followers' start-up speeds: a guard stops seed 1 early
    scn = recording(attack_free(onboard(t_final=3.0, max_speed=0.6)))
    s = run_streams(scn, [1])
    assert s.failed.tolist() == [True]
    kept = np.isfinite(s.nis[0, 0])
    assert 0 < kept.sum() < len(s.time) and kept[: kept.sum()].all()  # samples, then NaN
    assert s.hours == pytest.approx(4 * kept.sum() / 100.0 / 3600.0)


def test_evaluate_counts_detections_delays_and_false_alarms_as_it_says():
    from phalanx.detection._evaluate import evaluate

    scn = onboard(t_final=8.0)
    study = evaluate(scn, ["cusum"], false_alarms="600/h", attacks=["bias"],
                     amplitude=0.5, onset=3.0, window=3.0, runs=4, attack_runs=3)  # fmt: skip
    ds = study.dataset
    cal = study.calibrations["cusum"]
    assert cal.runs == 4 and float(ds.threshold.sel(detector="cusum")) == cal.threshold
    # a 0.5 m/s bias is seen in every run, within the window, after the onset
    bias = ds.sel(detector="cusum", attack="bias")
    assert float(bias.probability) == 1.0 and 0.0 <= float(bias.delay_median) <= 3.0
    assert float(bias.auc) > 0.9
    # by hand from the same streams: the first alarm at or after the onset
    from phalanx.detection import recording, run_streams
    from phalanx.detection._evaluate import attack_tables

    attacked = recording(scn.replace({"attacks": attack_tables("bias", 0, 3.0, 0.5)}))
    s = run_streams(attacked, list(range(1_000_000, 1_000_003)))
    det = build_detector("cusum", {}, threshold=cal.threshold)
    with jax.enable_x64(True):
        _, alarm = replay(det, jnp.asarray(np.nan_to_num(s.nis)))
    fleet = np.asarray(alarm).any(axis=1)
    k0 = int(np.searchsorted(s.time, 3.0 - 1e-9))
    first = [s.time[k0 + int(np.argmax(a[k0:]))] - 3.0 for a in fleet]
    assert float(bias.delay_median) == pytest.approx(float(np.median(first)))
    # the ROC runs through (0, 0) and (1, 1) at the grid's ends
    fa, pd_ = bias.roc_false_alarm.values, bias.roc_detection.values
    assert fa.min() == 0.0 and pd_.max() == 1.0 and np.all((0 <= fa) & (fa <= 1))
