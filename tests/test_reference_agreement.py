"""The JAX engine against the independent NumPy/SciPy reference (tests/reference/), sine attack,
first 20 s, sampled at 100 Hz.

Tolerances, and why:
* The reference integrates with DOP853 at rtol 1e-9, restarting at every discontinuity and at
  every zero crossing of e1, e2 (the |e| kinks of eq. 18); against an rtol 1e-12 run its error is
  <= 1e-9 in e1, e2 up to 17 s (tests/reference/closed_loop_numpy.py docstring).
* The engine runs Dopri8 at rtol 1e-10, atol 1e-12; it steps over the kinks, which costs it
  roughly an order of magnitude: measured differences are <= 3e-9 in e1, e2 and <= 1e-4 N m in tau.
  We assert 1e-7 (m, rad) and 1e-2 N m: a 30x margin that still catches any modelling
  difference (a wrong sign or term gives errors of 1e-2 or more within the first second).
* Follower 4 starts a bounded high-frequency oscillation of omega and tau at about 15 s (the
  attack-bound estimates make the robust tanh terms high-gain); there differences between any two
  accurate integrations grow ~100x in 3 s, so on [15, 20] s follower 4 is held to 1e-4 and 1 N m.
* The shipped default (Tsit5, rtol 1e-6, atol 1e-8) is checked too, to 1e-4 up to 15 s: that is
  the accuracy of every `phalanx run` with default settings.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import phalanx  # noqa: F401  (float64)
from phalanx.scenario._build import build
from phalanx.scenario._load import load_scenario
from phalanx.sim._simulate import integrate
from reference.closed_loop_numpy import simulate_reference

T_FINAL = 20.0
TS = np.round(np.arange(0, int(T_FINAL * 100) + 1) / 100.0, 12)


@pytest.fixture(scope="module")
def reference():
    return simulate_reference(TS, attack="sine", compensate=True, rtol=1e-9, atol=1e-11)


@pytest.fixture(scope="module")
def built():
    return build(load_scenario("paper-sine", [f"sim.t_final={T_FINAL}"]))


def _engine(built, **settings):
    s = dataclasses.replace(built.settings, **settings)
    traj = integrate(built.loop, built.y0, T_FINAL, 100.0, s, built.guards)
    assert traj.failure is None
    np.testing.assert_allclose(traj.ts, TS, atol=1e-12)
    return traj.record


def _max_diff(a, b, window, followers=slice(None)):
    w = (TS >= window[0]) & (TS <= window[1])
    d = np.abs(np.asarray(a)[w][:, followers] - np.asarray(b)[w][:, followers])
    return d.reshape(d.shape[0], d.shape[1], -1).max(axis=(0, 2))


def _scalars(rec) -> dict[str, np.ndarray]:
    """Per-follower scalar signals of the engine, under the reference's names."""
    return {
        "e1": rec.e1,
        "e2": rec.e2,
        "l": rec.l,
        "e3": rec.controller.e3,
        "a_hat_v": rec.controller.a_hat[..., 0],
        "a_hat_w": rec.controller.a_hat[..., 1],
    }


@pytest.mark.slow
def test_accurate_engine_matches_reference(built, reference):
    rec = _engine(built, method="dopri8", rtol=1e-10, atol=1e-12)
    # all followers before the oscillation of follower 4, followers 1-3 throughout
    windows = [  # (window, follower columns, robot columns): all robots, then all but robot 4
        ((0.0, 15.0), slice(None), slice(None)),
        ((15.0, T_FINAL), slice(0, 3), slice(0, 4)),
    ]
    for window, followers, robots in windows:
        for name, ours in _scalars(rec).items():
            diff = _max_diff(ours, reference[name], window, followers)
            # a_hat (~5) integrates |e1| + |e2|/l, so it accumulates the kink errors: 1e-6
            tol = 1e-6 if name.startswith("a_hat") else 1e-7
            assert (diff < tol).all(), (name, window, diff)
        assert (_max_diff(rec.tau, reference["tau"], window, followers) < 1e-2).all(), window
        assert (
            _max_diff(rec.controller.rbf_out, reference["rbf_out"], window, followers) < 1e-2
        ).all()
        for k, name in enumerate(("x", "y", "theta")):
            assert (_max_diff(rec.pose[..., k], reference[name], window, robots) < 1e-7).all()
    late = (15.0, T_FINAL)
    assert (_max_diff(rec.e1, reference["e1"], late, slice(3, 4)) < 1e-4).all()
    assert (_max_diff(rec.e2, reference["e2"], late, slice(3, 4)) < 1e-4).all()
    assert (_max_diff(rec.tau, reference["tau"], late, slice(3, 4)) < 1.0).all()


@pytest.mark.slow
def test_default_engine_matches_reference(built, reference):
    rec = _engine(built)
    for name in ("e1", "e2"):
        assert (_max_diff(getattr(rec, name), reference[name], (0.0, 15.0)) < 1e-4).all(), name
    assert (_max_diff(rec.tau, reference["tau"], (0.0, 15.0)) < 0.1).all()
