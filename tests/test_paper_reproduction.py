"""The paper's claims (Section 4), reproduced on the bundled scenarios over the full 80 s.

Thresholds are the issue's reading of Figures 4 and 8: every follower's RMS |e1| and |e2| over
t in [10, 80] s below 0.03 (m, rad); the max below 0.06 under the sine attack and below 0.15
under the impulse attack; freezing a_hat at 0 (no attack compensation) makes the sine-attack RMS
errors at least 5x larger.
"""

from __future__ import annotations

import numpy as np
import pytest

from phalanx.analysis._metrics import formation_table
from phalanx.io._results import to_dataset
from phalanx.scenario._build import build
from phalanx.scenario._load import load_scenario
from phalanx.sim._simulate import integrate


def _run(name: str, overrides: list[str] | None = None):
    built = build(load_scenario(name, overrides or []))
    traj = integrate(
        built.loop, built.y0, built.t_final, built.sample_rate, built.settings, built.guards
    )
    return to_dataset(built, traj)


@pytest.fixture(scope="module")
def sine():
    return _run("paper-sine")


@pytest.fixture(scope="module")
def impulse():
    return _run("paper-impulse")


@pytest.fixture(scope="module")
def sine_without_compensation():
    return _run("paper-sine", ["controller.attack_compensation=false"])


@pytest.mark.slow
@pytest.mark.parametrize("case, max_bound", [("sine", 0.06), ("impulse", 0.15)])
def test_formation_errors_stay_small(case, max_bound, request):
    ds = request.getfixturevalue(case)
    assert ds.attrs["status"] == "ok", ds.attrs["failure"]
    assert float(ds.time[-1]) == pytest.approx(80.0)
    m = formation_table(ds, t_start=10.0)
    for name in ("rms_e1", "rms_e2"):
        assert (m[name] < 0.03).all(), f"{case} {name}: {m[name].values}"
    for name in ("max_e1", "max_e2"):
        assert (m[name] < max_bound).all(), f"{case} {name}: {m[name].values}"


@pytest.mark.slow
def test_initial_errors_decay_within_a_few_seconds(sine):
    """Figure 4: the errors at the start drop quickly, in less than a few seconds."""
    f = sine.sel(robot=sine.robot[sine.leader >= 0])
    start = np.abs(f.e1.isel(time=0)).max() + np.abs(f.e2.isel(time=0)).max()
    later = np.abs(f.e1.sel(time=slice(5, 10))).max() + np.abs(f.e2.sel(time=slice(5, 10))).max()
    assert float(start) > 0.5
    assert float(later) < 0.1 * float(start)


@pytest.mark.slow
def test_attack_compensation_buys_at_least_5x(sine, sine_without_compensation):
    secure = formation_table(sine, t_start=10.0)
    frozen = formation_table(sine_without_compensation, t_start=10.0)
    frozen_ds = sine_without_compensation
    assert (frozen_ds.a_hat_v.sel(robot=frozen_ds.robot[frozen_ds.leader >= 0]) == 0).all()
    for name in ("rms_e1", "rms_e2"):
        ratio = frozen[name] / secure[name]
        assert (ratio >= 5.0).all(), f"{name}: ratio {ratio.values}"


@pytest.mark.slow
def test_attack_bound_estimates_exceed_the_true_bound(sine):
    """Section 4 / Figure 6: the estimates a_hat compensate the (unknown) attack bounds 1, 1."""
    f = sine.sel(robot=sine.robot[sine.leader >= 0])
    assert (f.a_hat_v.isel(time=-1) > 1.0).all()
    assert (f.a_hat_w.isel(time=-1) > 1.0).all()
    np.testing.assert_allclose(np.abs(f.attack_v).max("time"), 1.0, atol=1e-3)


@pytest.mark.slow
def test_follower_4_oscillates_from_about_11_to_about_25_s(sine):
    """README and docs/findings.md section 2: follower 4's ~2.5 Hz torque oscillation lives in
    t ~ 11-25 s (their command: phalanx metrics --window 11:25, then 26:80)."""
    from phalanx.analysis._metrics import comparison_table

    def share(window):
        return float(comparison_table(sine, window=window).hf_tau.sel(robot=4))

    assert share("11:25") > 0.95 and share("26:80") < 0.01 and share("0:11") < 0.05


@pytest.mark.slow
def test_runs_are_bit_identical():
    a = _run("paper-impulse", ["sim.t_final=1.0"])
    b = _run("paper-impulse", ["sim.t_final=1.0"])
    for name in a.data_vars:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
