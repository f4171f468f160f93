"""The detectors against hand-computed sequences (detect/_detectors.py), and `replay` of a
recorded stream against the loop's own detector (the same functions, so the calibrated
threshold is the loop's)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phalanx.detect import ChiSquared, Cusum, WindowedChiSquared, replay

G = [1.0, 5.0, 0.5, 7.0, 6.0, 0.0, 9.0, 2.0]


def _run(detector, g):
    with jax.enable_x64(True):
        stat, alarm = replay(detector, jnp.asarray(g, jnp.float64))
    return np.asarray(stat), np.asarray(alarm)


def f64(x):
    with jax.enable_x64(True):
        return jnp.asarray(x, jnp.float64)


def test_cusum_against_a_hand_computed_sequence():
    # s_k = max(0, s_{k-1} + g_k - 2), alarm when s_k > 6, then s = 0:
    # 0 -> max(0, -1) = 0; 0 + 3 = 3; 3 - 1.5 = 1.5; 1.5 + 5 = 6.5 > 6 alarm, reset;
    # 0 + 4 = 4; 4 - 2 = 2; 2 + 7 = 9 > 6 alarm, reset; 0 + 0 = 0
    stat, alarm = _run(Cusum(threshold=f64(6.0), drift=f64(2.0)), G)
    np.testing.assert_allclose(stat, [0.0, 3.0, 1.5, 6.5, 4.0, 2.0, 9.0, 0.0])
    assert alarm.tolist() == [False, False, False, True, False, False, True, False]


def test_chi_squared_is_the_sample_itself():
    stat, alarm = _run(ChiSquared(threshold=f64(5.5)), G)
    np.testing.assert_allclose(stat, G)
    assert alarm.tolist() == [g > 5.5 for g in G]


def test_windowed_chi_squared_sums_the_last_n_samples():
    stat, alarm = _run(WindowedChiSquared(threshold=f64(12.0), window=3), G)
    # the running sums of three: 1, 6, 6.5, 12.5, 13.5, 13, 15, 11
    np.testing.assert_allclose(stat, [1.0, 6.0, 6.5, 12.5, 13.5, 13.0, 15.0, 11.0])
    assert alarm.tolist() == [False, False, False, True, True, True, True, False]


def test_samples_before_a_followers_first_are_skipped():
    started = np.array([False, False, True, True, True, True, True, True])
    with jax.enable_x64(True):
        stat, alarm = replay(
            Cusum(threshold=f64(6.0), drift=f64(2.0)), jnp.asarray(G), jnp.asarray(started)
        )
    later, _ = _run(Cusum(threshold=f64(6.0), drift=f64(2.0)), G[2:])
    np.testing.assert_allclose(np.asarray(stat)[2:], later)
    assert not np.asarray(alarm)[:2].any() and (np.asarray(stat)[:2] == 0).all()


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.floats(0.0, 50.0), min_size=1, max_size=40),
    st.floats(0.1, 10.0),
    st.floats(1.0, 60.0),
)
def test_cusum_is_pages_recursion(g, drift, threshold):
    stat, alarm = _run(Cusum(threshold=f64(threshold), drift=f64(drift)), g)
    s, want_s, want_a = 0.0, [], []
    for x in g:
        s = max(0.0, s + x - drift)
        want_s.append(s)
        want_a.append(s > threshold)
        s = 0.0 if s > threshold else s
    np.testing.assert_allclose(stat, want_s, rtol=1e-12, atol=1e-12)
    assert alarm.tolist() == want_a


@pytest.mark.parametrize("shape", [(3, 8), (2, 3, 8)])
def test_replay_runs_each_leading_index_as_its_own_stream(shape):
    rng = np.random.default_rng(0)
    g = rng.chisquare(2, shape)
    det = Cusum(threshold=f64(5.0), drift=f64(2.5))
    stat, alarm = _run(det, g)
    for idx in np.ndindex(shape[:-1]):
        one, one_alarm = _run(det, g[idx])
        np.testing.assert_array_equal(stat[idx], one)
        np.testing.assert_array_equal(alarm[idx], one_alarm)


def test_a_registered_detector_is_a_scenario_kind_and_replays():
    import pydantic

    import phalanx as px
    from phalanx.detection._calibrate import build_detector

    class Ewma(px.Detector):
        alpha: jax.Array

        def init(self):
            return jnp.zeros(())

        def update(self, state, g):
            s = (1.0 - self.alpha) * state + self.alpha * g
            return s, s

    class EwmaOptions(pydantic.BaseModel):
        alpha: float = 0.1

    px.register_detector("ewma-test", Ewma, EwmaOptions)
    assert "ewma-test" in px.detector_kinds()
    with pytest.raises(px.PluginError):
        px.register_detector("ewma-test", Ewma, EwmaOptions)
    stat, _ = _run(build_detector("ewma-test", {"alpha": 0.5}, threshold=3.0), [2.0, 4.0, 0.0])
    np.testing.assert_allclose(stat, [1.0, 2.5, 1.25])
    scn = px.load_scenario("paper-sine", ["sim.control_rate=100", "sim.t_final=0.2"]).replace(
        {"detector": {"kind": "ewma-test", "alpha": 0.2, "threshold": 5.0}}
    )
    ds = px.simulate(scn)
    assert "detector_statistic" in ds and np.isfinite(ds.detector_statistic[:, 1:]).all()
