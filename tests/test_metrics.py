"""Metrics on signals with known answers (tiny synthetic Datasets, no simulation)."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import phalanx as px
from phalanx._errors import ResultError
from phalanx.analysis import _metrics as mt

RATE = 100.0
T = np.arange(0, int(20 * RATE) + 1) / RATE  # 0..20 s


def da(values, robots=(1,)) -> xr.DataArray:
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        values = values[:, None]
    return xr.DataArray(values, dims=("time", "robot"), coords={"time": T, "robot": list(robots)})


def tau_da(right, left) -> xr.DataArray:
    v = np.stack([right, left], -1)[:, None, :]
    return xr.DataArray(
        v,
        dims=("time", "robot", "wheel"),
        coords={"time": T, "robot": [1], "wheel": ["right", "left"]},
    )


def test_iae_itae_rms_of_a_step():
    step = np.where(T >= 5.0, 2.0, 0.0)
    e = da(step)
    assert float(mt.iae(e).item()) == pytest.approx(2.0 * 15.0, abs=0.02)  # 2 * (20 - 5)
    # int_5^20 2 t dt = 20^2 - 5^2 = 375
    assert float(mt.itae(e).item()) == pytest.approx(375.0, rel=1e-3)
    assert float(mt.rms(e, 10.0).item()) == pytest.approx(2.0)
    assert float(mt.peak(e).item()) == 2.0


def test_sine_metrics():
    a, f = 0.5, 0.5
    e = da(a * np.sin(2 * np.pi * f * T))
    assert float(mt.rms(e).item()) == pytest.approx(a / np.sqrt(2), rel=1e-3)
    assert float(mt.iae(e).item()) == pytest.approx(20 * 2 * a / np.pi, rel=1e-3)  # mean |sin|
    assert float(mt.peak(e).item()) == pytest.approx(a, rel=1e-6)
    # total variation per second of a sine: 4 A f
    tv = mt.total_variation_rate(e, dim="none")
    assert float(tv.item()) == pytest.approx(4 * a * f, rel=1e-3)
    # a cosine (|e| = a at the last sample) never settles into a band smaller than a
    assert np.isnan(float(mt.settling_time(da(a * np.cos(2 * np.pi * f * T)), 0.1).item()))
    # the sine ends at 0: inside the band from the last crossing of |e| = 0.1 on
    last = float(mt.settling_time(e, 0.1).item())
    assert 19.9 < last <= 20.0
    assert np.isnan(float(mt.settling_time(e, 0.1, hold=1.0).item()))  # not held for 1 s
    # the ultimate bound (last quarter of the run) is the amplitude
    assert float(mt.ultimate_bound(e).item()) == pytest.approx(a, rel=1e-3)


def test_exponential_settling_and_ultimate_bound():
    e = da(np.exp(-T / 2.0))  # |e| <= 0.05 from t = 2 ln 20 = 5.99 s
    ts = float(mt.settling_time(e, 0.05).item())
    assert ts == pytest.approx(2.0 * np.log(20.0), abs=1.0 / RATE + 1e-9)
    assert float(mt.settling_time(e, 2.0).item()) == 0.0  # always inside
    assert float(mt.settling_time(e, 0.05, hold=5.0).item()) == pytest.approx(ts)
    assert float(mt.ultimate_bound(e, tail=0.25).item()) == pytest.approx(np.exp(-15 / 2), rel=1e-6)
    assert float(mt.iae(e).item()) == pytest.approx(2.0 * (1 - np.exp(-10)), rel=1e-4)


def test_effort_and_peak_torque():
    tau = tau_da(np.full_like(T, 3.0), np.full_like(T, -4.0))
    assert float(mt.control_effort(tau).item()) == pytest.approx(25.0 * 20.0)
    assert float(mt.peak(tau).item()) == 4.0
    assert float(mt.total_variation_rate(tau).item()) == 0.0


def test_high_frequency_fraction_and_dominant_frequency():
    slow = np.sin(2 * np.pi * 0.1 * T)
    fast = 0.5 * np.sin(2 * np.pi * 2.5 * T)
    assert float(mt.high_frequency_fraction(tau_da(slow, slow)).item()) < 0.02
    frac = float(mt.high_frequency_fraction(tau_da(slow + fast, slow)).item())
    # power ratio: fast 0.25 A^2 on one wheel against 1 + 1 + 0.25 in total
    assert frac == pytest.approx(0.25 / 2.25, abs=0.02)
    assert float(mt.dominant_frequency(tau_da(slow + fast, slow)).item()) == pytest.approx(
        2.5, abs=0.06
    )
    omega = da(fast)
    assert float(mt.high_frequency_fraction(omega, dim=None).item()) == pytest.approx(1.0, abs=1e-3)


def _result(attack_amplitude=1.0):
    """A two-robot result-like Dataset with every variable comparison_table reads."""
    n = len(T)
    robots = [0, 1]
    z = np.zeros((n, 2))
    e1 = z.copy()
    e1[:, 1] = np.exp(-T)
    a_v = z.copy()
    a_v[:, 1] = attack_amplitude * np.sin(2 * np.pi * 0.1 * T)
    a_hat = np.full((n, 2), np.nan)
    a_hat[:, 1] = 3.0 * (1 - np.exp(-T))
    tau = np.zeros((n, 2, 2))
    tau[:, 1, 0] = 2.0
    dims = ("time", "robot")
    data = {
        "e1": (dims, e1),
        "e2": (dims, 0.5 * e1),
        "omega": (dims, z),
        "tau": (("time", "robot", "wheel"), tau),
        "attack_v": (dims, a_v),
        "attack_w": (dims, z),
        "a_hat_v": (dims, a_hat),
        "a_hat_w": (dims, a_hat * 0),
        "leader": (("robot",), np.array([-1, 0])),
    }
    return xr.Dataset(data, coords={"time": T, "robot": robots, "wheel": ["right", "left"]})


def test_comparison_table_and_estimates():
    table = mt.comparison_table(_result(), t_start=0.0)
    r = table.sel(robot=1)
    assert list(table.robot.values) == [1]  # followers only
    assert float(r.iae_e1) == pytest.approx(1 - np.exp(-20), rel=1e-4)
    assert float(r.a_v_bound) == pytest.approx(1.0, abs=1e-3)
    assert float(r.a_hat_v_max) == pytest.approx(3.0, rel=1e-6)
    assert float(r.a_hat_v_ratio) == pytest.approx(3.0, rel=1e-3)
    assert np.isnan(float(r.a_hat_w_ratio))  # no attack on omega: no ratio
    assert float(r.effort) == pytest.approx(4.0 * 20.0)
    summary = mt.formation_summary(table)
    assert list(summary.stat.values) == ["mean", "max"]
    assert set(mt.COMPARISON_COLUMNS) == set(table.data_vars)


def test_empty_window_gives_nan():
    e = da(np.ones_like(T))
    assert np.isnan(float(mt.iae(e, 30.0).item()))
    assert np.isnan(float(mt.settling_time(e, 0.1, 30.0).item()))
    assert np.isnan(float(mt.total_variation_rate(e, 30.0, dim="none").item()))


def test_run_metrics_draws_from_both_tables():
    ds = _result()
    assert tuple(mt.formation_table(ds, 2.0).data_vars) == mt.FORMATION_COLUMNS
    same = {"peak_e1": "max_e1", "peak_e2": "max_e2"}  # one quantity, one name in a sweep
    assert set(mt.RUN_METRICS) == set(mt.FORMATION_COLUMNS) | set(mt.COMPARISON_COLUMNS) - set(same)
    comparison, formation = mt.comparison_table(ds, 2.0), mt.formation_table(ds, 2.0)
    for alias, name in same.items():
        np.testing.assert_array_equal(comparison[alias].values, formation[name].values)
    names = ("max_e1", "hf_tau", "a_hat_v_max", "rms_e2")
    got = mt.run_metrics(ds, names, t_start=2.0)
    assert tuple(got.data_vars) == names  # in the order asked for
    formation, comparison = mt.formation_table(ds, 2.0), mt.comparison_table(ds, 2.0)
    for n in names:
        want = formation[n] if n in formation else comparison[n]
        np.testing.assert_array_equal(got[n].values, want.values)


def test_high_frequency_fraction_needs_a_window_of_two_periods_of_the_cutoff():
    slow = tau_da(np.sin(2 * np.pi * 0.2 * T), np.zeros_like(T))
    assert float(mt.high_frequency_fraction(slow, 1.0, t_start=0.0).item()) < 0.05
    assert float(mt.high_frequency_fraction(slow, 1.0, t_start=18.0).item()) < 0.005  # 2 s
    short = mt.high_frequency_fraction(slow, 1.0, t_start=18.5)  # 1.5 s: the Hann lobe spills
    assert np.isnan(float(short.item()))
    coarse = slow.isel(time=slice(None, None, 50))  # 2 Hz samples: nothing above 1 Hz to see
    assert np.isnan(float(mt.high_frequency_fraction(coarse, 1.0).item()))


# ----------------------------------------------------------------- spectra (Welch, Hann)


def _raw_fft_fraction(x: np.ndarray, rate: float, cutoff: float = 1.0) -> float:
    """What the metric computed before: a rectangular-window DFT of the mean-removed signal."""
    power = np.abs(np.fft.rfft(x - x.mean())) ** 2
    freqs = np.fft.rfftfreq(len(x), 1 / rate)
    return float(power[freqs > cutoff].sum() / power[freqs > 0].sum())


def test_a_slow_sine_over_a_non_integer_number_of_periods_does_not_leak():
    t = np.arange(0, int(5.9 * RATE) + 1) / RATE  # 1.77 periods of 0.3 Hz
    x = np.sin(2 * np.pi * 0.3 * t)
    e = xr.DataArray(x[:, None], dims=("time", "robot"), coords={"time": t, "robot": [1]})
    assert float(mt.high_frequency_fraction(e, dim=None).item()) < 0.005
    assert _raw_fft_fraction(x, RATE) > 0.015  # the leak the Hann taper removes
    both = e + 0.2 * np.sin(2 * np.pi * 3.0 * e.time)
    assert float(mt.dominant_frequency(both, dim=None).item()) == pytest.approx(3.0, abs=0.02)
    # power fraction of the 3 Hz part: 0.02 / (0.5 + 0.02)
    frac = float(mt.high_frequency_fraction(both, dim=None).item())
    assert frac == pytest.approx(0.02 / 0.52, rel=0.1)


def test_dominant_frequency_is_refined_between_bins_and_needs_a_peak():
    off_bin = da(np.sin(2 * np.pi * 0.1 * T) + 0.3 * np.sin(2 * np.pi * 2.53 * T))
    assert float(mt.dominant_frequency(off_bin, dim=None).item()) == pytest.approx(2.53, abs=0.01)
    # a spectrum that only falls off past the cutoff has no peak there: no frequency
    assert np.isnan(float(mt.dominant_frequency(da(np.sin(2 * np.pi * 0.1 * T)), dim=None).item()))
    assert np.isnan(float(mt.dominant_frequency(da(np.full_like(T, 2.0)), dim=None).item()))


def test_a_nan_signal_has_no_high_frequency_fraction():
    """A velocity-driven plant's torque is NaN: its fraction is NaN, not 0."""
    tau = tau_da(np.full_like(T, np.nan), np.full_like(T, np.nan))
    assert np.isnan(float(mt.high_frequency_fraction(tau).item()))
    assert float(mt.high_frequency_fraction(tau_da(np.ones_like(T), np.ones_like(T))).item()) == 0


# ----------------------------------------------------------------- the analysis window


def _ds_until(t_end: float, t_final: float | None = None) -> xr.Dataset:
    ds = _result().sel(time=slice(None, t_end))
    if t_final is not None:
        ds.attrs["t_final"] = t_final
    return ds


def test_metrics_of_a_20_s_run_are_unchanged():
    """A 20 s run keeps the paper's window t >= 10 s, and every non-spectral metric its value
    from before windows and Welch spectra (computed then, on this Dataset)."""
    before = {
        "rms_e1": 1.0197436209691715e-05, "max_e1": 4.5399929762484854e-05,
        "rms_e2": 5.098718104845858e-06, "max_e2": 2.2699964881242427e-05, "peak_tau": 2.0,
        "iae_e1": 4.539824692380363e-05, "itae_e1": 0.0004993593478252316,
        "iae_e2": 2.2699123461901815e-05, "itae_e2": 0.0002496796739126158, "settle_e1": 3.0,
        "settle_e2": 2.31, "ub_e1": 3.059023205018258e-07, "ub_e2": 1.529511602509129e-07,
        "effort": 80.0, "tv_tau": 0.0, "a_hat_v_max": 2.999999993816539, "a_v_bound": 1.0,
        "a_hat_v_ratio": 2.999999993816539, "a_hat_w_max": 0.0, "a_w_bound": 0.0,
    }  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("error", mt.MetricWarning)  # nothing here is undetermined
        df = mt.metrics(_result())
    for name, value in before.items():
        assert float(df[name].iloc[0]) == pytest.approx(value, rel=1e-12, abs=1e-15), name
    assert np.isnan(df.a_hat_w_ratio.iloc[0])  # no attack on omega: undefined, not warned
    assert df.attrs["window"] == mt.Window(10.0, 20.0, "t >= 10 s (the paper's window)")
    assert df.attrs["warnings"] == []


@pytest.mark.parametrize(
    ("t_end", "t_final", "want"),
    [
        (20.0, None, (10.0, 20.0, "t >= 10 s (the paper's window)")),
        (5.0, None, (2.5, 5.0, "t in [2.5, 5] s (second half of a 5 s run)")),
        (19.0, None, (9.5, 19.0, "t in [9.5, 19] s (second half of a 19 s run)")),
        (3.0, 80.0, (10.0, 80.0, "t >= 10 s (the paper's window)")),  # a run that failed
    ],
)
def test_default_window(t_end, t_final, want):
    assert tuple(mt.analysis_window(_ds_until(t_end, t_final))) == want


@pytest.mark.parametrize(
    ("spec", "want"),
    [
        ("10:15", (10.0, 15.0, "t in [10, 15] s")),
        (" 4 : ", (4.0, 20.0, "t >= 4 s")),
        (":8", (0.0, 8.0, "t in [0, 8] s")),
        (":", (0.0, 20.0, "t in [0, 20] s (the whole run)")),
        ((2, None), (2.0, 20.0, "t >= 2 s")),
        ([2.5, 20], (2.5, 20.0, "t in [2.5, 20] s")),
    ],
)
def test_explicit_windows(spec, want):
    assert tuple(mt.analysis_window(_result(), spec)) == want


@pytest.mark.parametrize(
    ("spec", "why"),
    [
        ("abc", "not of the form START:END"),
        ("5", "not of the form START:END"),
        ("a:5", "'a' is not a number"),
        ("10:5", "its start must come before its end"),
        ("3:3", "its start must come before its end"),
        ("-1:", "outside the run"),
        (":100", "outside the run"),
        ("30:", "outside the run"),
        ("nan:", "its ends must be finite"),
        ((1, 2, 3), "not a (start, end) pair"),
        ((True, None), "True is not a number"),
    ],
)
def test_bad_windows_name_the_window_and_the_run(spec, why):
    with pytest.raises(ResultError, match=re.escape(why)) as err:
        mt.metrics(_result(), window=spec)
    assert "the run spans t in [0, 20] s" in str(err.value) and "analysis window" in str(err.value)


def test_the_window_s_end_ends_the_run_for_the_run_wide_metrics():
    df = mt.metrics(_result(), window="0:10")
    assert float(df.effort.iloc[0]) == pytest.approx(4.0 * 10.0)  # tau_right = 2 up to 10 s
    assert float(df.ub_e1.iloc[0]) == pytest.approx(np.exp(-7.5), rel=1e-6)  # t in [7.5, 10]
    assert float(df.rms_e1.iloc[0]) == pytest.approx(float(mt.rms(_result().e1, 0, 10)[1]))


def test_t_start_is_the_older_spelling_of_an_open_window():
    ds = _result()
    legacy = mt.metrics(ds, 2.0)
    assert legacy.attrs["window"].description == "t >= 2 s"
    pd.testing.assert_frame_equal(legacy, mt.metrics(ds, window="2:"), check_like=True)
    with pytest.raises(TypeError):
        mt.metrics(ds, 2.0, window="2:")


# ----------------------------------------------------------------- MetricWarning


def _caught(ds, **kwargs) -> tuple[list[str], object]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", mt.MetricWarning)
        df = mt.metrics(ds, **kwargs)
    said = [str(w.message) for w in caught if issubclass(w.category, mt.MetricWarning)]
    assert said == df.attrs["warnings"]
    return said, df


def test_a_5_s_run_gives_numbers_without_warnings():
    said, df = _caught(_ds_until(5.0))
    assert said == []
    assert df.attrs["window"].description == "t in [2.5, 5] s (second half of a 5 s run)"
    no_omega_attack = ["a_hat_w_ratio", "a_hat_w_ratio_end"]
    assert np.isfinite(df.drop(columns=[*no_omega_attack, "f_tau"]).to_numpy(float)).all()


def test_what_the_data_cannot_tell_is_warned_with_its_reason():
    said, _ = _caught(_ds_until(1.5))  # window [0.75, 1.5] s; e1 = exp(-t) > 0.05 at 1.5 s
    assert "hf_tau, f_tau, hf_omega of robot 1: window 0.75 s too short for a spectrum below " \
        "1 Hz (needs at least 2 s)" in said  # fmt: skip
    assert any(m.startswith("settle_e1 of robot 1: never settles: |e1| <= 0.05 m") for m in said)
    assert not any("ratio" in m or "a_hat_w" in m for m in said)  # no attack on omega: undefined


def test_a_run_that_failed_before_the_window_says_so():
    said, df = _caught(_ds_until(3.0, t_final=80.0))
    assert df.rms_e1.isna().all()
    assert any(
        m.startswith("rms_e1, max_e1, rms_e2, max_e2, ")
        and m.endswith(
            "no samples in the window t >= 10 s (the paper's window): the data ends at 3 s"
        )
        for m in said
    ), said


def test_a_follower_without_torque_is_not_warned_about():
    """A velocity-driven plant has no torque: its torque metrics are NaN and that is their value."""
    ds = _result()
    ds["tau"] = ds.tau.where(ds.robot != 1)
    said, df = _caught(ds)
    assert df[["peak_tau", "effort", "tv_tau", "hf_tau", "f_tau"]].isna().all().all()
    assert said == []


def test_a_metric_warning_points_at_the_line_that_called_phalanx():
    """However deep inside phalanx the warning arises (metrics directly, or through the
    report's frame that compare and sweeps use), it names the user's file and line."""
    from phalanx.analysis._report import metrics_frame

    ds = _ds_until(1.5)
    for call in (lambda: px.metrics(ds), lambda: metrics_frame({"run": ds})):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", mt.MetricWarning)
            call()
        assert caught, "the short run warns"
        assert {w.filename for w in caught} == {__file__}
