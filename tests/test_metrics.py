"""Metrics on signals with known answers (tiny synthetic Datasets, no simulation)."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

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


def test_high_frequency_fraction_needs_a_window_longer_than_one_over_the_cutoff():
    slow = tau_da(np.sin(2 * np.pi * 0.2 * T), np.zeros_like(T))
    assert float(mt.high_frequency_fraction(slow, 1.0, t_start=0.0).item()) < 0.05
    short = mt.high_frequency_fraction(slow, 1.0, t_start=19.5)  # 0.5 s: bins 2 Hz apart
    assert np.isnan(float(short.item()))
    coarse = slow.isel(time=slice(None, None, 50))  # 2 Hz samples: nothing above 1 Hz to see
    assert np.isnan(float(mt.high_frequency_fraction(coarse, 1.0).item()))
