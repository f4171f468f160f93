"""Sanity checks of the NumPy reference simulation on its own (no phalanx involved)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from . import closed_loop_numpy as ref

H = 1e-3  # sample spacing of the short reference trajectory [s]
T_SHORT = 2.0
LEADER_OF = {1: 0, 2: 0, 3: 1, 4: 2}


@pytest.fixture(scope="module")
def short_run() -> dict[str, np.ndarray]:
    """The sine-attack closed loop on [0, 2] s sampled at 1 kHz, tight tolerances.

    Tight, so that the dense-output samples are smooth enough for the finite differences below
    (at the default rtol their interpolation error, ~1e-9, is amplified 1/H-fold).
    """
    t = np.arange(round(T_SHORT / H) + 1) * H
    return ref.simulate_reference(t, rtol=1e-11, atol=1e-13)


def ddt(f: np.ndarray) -> np.ndarray:
    """Fourth-order central difference along axis 0 (the two samples at each end are lost)."""
    return (-f[4:] + 8.0 * f[3:-1] - 8.0 * f[1:-3] + f[:-4]) / (12.0 * H)


def straddles_zero(f: np.ndarray) -> np.ndarray:
    """Where the 5-point stencil of `ddt` contains a sign change of f."""
    window = np.stack([f[k : f.size - 4 + k] for k in range(5)])
    return np.any(np.sign(window) != np.sign(window[0]), axis=0)


def mid(f: np.ndarray) -> np.ndarray:
    """The samples where `ddt` is defined."""
    return f[2:-2]


def test_initial_formation_errors_by_hand() -> None:
    out = ref.simulate_reference(np.array([0.0]))
    # Leader 0 at (0, 0, pi/4); sensors 0.3 ahead of followers heading pi/2 (straight up).
    # (0,1): dx = 3, dy = 2.7;  (0,2): dx = -3, dy = 2.7;  (1,3): dx = 3, dy = -0.3;
    # (2,4): dx = -3, dy = -0.3.  psi = theta_i - atan2(dy, dx), e2 = wrap(psi - psi_d).
    e1 = [math.hypot(3, 2.7) - 3] * 2 + [math.hypot(3, 0.3) - 3] * 2
    e2 = [
        -math.atan(0.9),  # pi/4 - atan(0.9) - pi/4
        math.atan(0.9) - math.pi / 2,  # pi/4 - (pi - atan(0.9)) + pi/4
        math.pi / 4 + math.atan(0.1),  # pi/2 + atan(0.1) - pi/4
        -math.pi / 4 - math.atan(0.1),  # pi/2 + pi - atan(0.1) + pi/4, wrapped
    ]
    np.testing.assert_allclose(out["e1"][0], e1, rtol=0, atol=1e-14)
    np.testing.assert_allclose(out["e2"][0], e2, rtol=0, atol=1e-14)
    np.testing.assert_allclose(out["l"][0], np.array(e1) + 3.0, rtol=0, atol=1e-14)
    # theta_r(0) = theta(0), alpha_f(0) = alpha(0), followers at rest, estimates zero.
    assert np.all(out["e3"][0] == 0.0)
    np.testing.assert_allclose(out["alpha_f"][0], out["alpha"][0], rtol=0, atol=1e-12)
    assert np.all(out["v"][0, 1:] == 0.0) and np.all(out["omega"][0, 1:] == 0.0)
    assert np.all(out["a_hat_v"][0] == 0.0) and np.all(out["a_hat_w"][0] == 0.0)
    assert np.all(out["rbf_out"][0] == 0.0)
    np.testing.assert_allclose(out["e4"][0], -out["alpha"][0], rtol=0, atol=1e-12)


@pytest.mark.slow
def test_output_shapes(short_run: dict[str, np.ndarray]) -> None:
    T = short_run["time"].size
    assert short_run["time"].shape == (T,)
    for key in ("x", "y", "theta", "v", "omega"):
        assert short_run[key].shape == (T, 5), key
    for key in ("l", "psi", "e1", "e2", "e3", "a_hat_v", "a_hat_w"):
        assert short_run[key].shape == (T, 4), key
    for key in ("tau", "rbf_out", "alpha_f", "e4"):
        assert short_run[key].shape == (T, 4, 2), key
    assert all(np.all(np.isfinite(v)) for v in short_run.values())


@pytest.mark.slow
def test_leader_follows_its_profile(short_run: dict[str, np.ndarray]) -> None:
    t = short_run["time"]
    np.testing.assert_allclose(short_run["v"][:, 0], 0.25 * (1 - np.cos(np.pi * t / 5)))
    assert np.all(short_run["omega"][:, 0] == 0.0)
    # Straight line at heading pi/4: x = y = s / sqrt(2), s = 0.25 (t - 5/pi sin(pi t / 5)).
    s = 0.25 * (t - 5 / np.pi * np.sin(np.pi * t / 5))
    np.testing.assert_allclose(short_run["x"][:, 0], s / np.sqrt(2), rtol=0, atol=1e-10)
    np.testing.assert_allclose(short_run["y"][:, 0], s / np.sqrt(2), rtol=0, atol=1e-10)


@pytest.mark.slow
def test_kinematics_eq2(short_run: dict[str, np.ndarray]) -> None:
    v, w, th = short_run["v"], short_run["omega"], short_run["theta"]
    np.testing.assert_allclose(ddt(short_run["x"]), mid(v * np.cos(th)), rtol=0, atol=1e-6)
    np.testing.assert_allclose(ddt(short_run["y"]), mid(v * np.sin(th)), rtol=0, atol=1e-6)
    np.testing.assert_allclose(ddt(th), mid(w), rtol=0, atol=1e-6)


@pytest.mark.slow
def test_leader_follower_rates_eq4(short_run: dict[str, np.ndarray]) -> None:
    """l' and psi' of eq. (4) (true, unattacked velocities) = d/dt of eq. (1) along the run."""
    out = short_run
    d = 0.3
    for j, i in LEADER_OF.items():
        col = j - 1
        l, psi = out["l"][:, col], out["psi"][:, col]
        phi = psi - out["theta"][:, i] + out["theta"][:, j]
        vi, wi = out["v"][:, i], out["omega"][:, i]
        vj, wj = out["v"][:, j], out["omega"][:, j]
        l_dot = vi * np.cos(psi) - vj * np.cos(phi) + d * wj * np.sin(phi)
        psi_dot = wi - vi * np.sin(psi) / l + vj * np.sin(phi) / l + d * wj * np.cos(phi) / l
        # Recompute eq. (1) from the poses, independently of the module's geometry.
        dx = out["x"][:, i] - out["x"][:, j] - d * np.cos(out["theta"][:, j])
        dy = out["y"][:, i] - out["y"][:, j] - d * np.sin(out["theta"][:, j])
        np.testing.assert_allclose(np.hypot(dx, dy), l, rtol=0, atol=1e-13)
        psi_from_poses = np.unwrap(out["theta"][:, i] - np.arctan2(dy, dx))
        np.testing.assert_allclose(ddt(np.hypot(dx, dy)), mid(l_dot), rtol=0, atol=1e-5)
        np.testing.assert_allclose(ddt(psi_from_poses), mid(psi_dot), rtol=0, atol=1e-5)


@pytest.mark.slow
def test_dynamics_eq3_and_controller_states(short_run: dict[str, np.ndarray]) -> None:
    """M v' + C(v) v + D v + tau_d = tau; the filter, theta_r and a_hat obey their laws."""
    out = short_run
    t = out["time"]
    R, r, c, m_b, m_w, J_c, J_w, J_m = 0.75, 0.15, 0.3, 30.0, 1.0, 15.625, 0.005, 0.0025
    m1 = r * (m_b + 2 * m_w) / 2 + J_w / r
    J = m_b * c**2 + 2 * m_w * R**2 + J_c + J_m
    m2 = r * J / (2 * R) + R * J_w / r
    M = np.array([[m1, m2], [m1, -m2]])
    D = np.array([[5.0, R * 5.0], [5.0, -R * 5.0]]) / r
    tau_d = np.stack([0.7 * np.cos(1.5 * t), 1.2 * np.sin(0.5 * t)], axis=-1)
    for col in range(4):
        vel = np.stack([out["v"][:, col + 1], out["omega"][:, col + 1]], axis=-1)  # (T, 2)
        w = vel[:, 1:2]
        Cv = (
            (r * m_b * c / (2 * R))
            * w
            * np.stack([vel[:, 0] - R * vel[:, 1], -vel[:, 0] - R * vel[:, 1]], axis=-1)
        )
        lhs = ddt(vel) @ M.T + mid(Cv + vel @ D.T + tau_d)
        tau = mid(out["tau"][:, col])
        np.testing.assert_allclose(lhs, tau, rtol=0, atol=1e-5 * np.abs(tau).max())

        alpha, alpha_f = out["alpha"][:, col], out["alpha_f"][:, col]
        np.testing.assert_allclose(
            ddt(alpha_f), mid(alpha - alpha_f) / 0.01, rtol=0, atol=1e-4 * np.abs(alpha).max()
        )
        np.testing.assert_allclose(out["w_f"][:, col], alpha_f - alpha, rtol=0, atol=1e-12)
        np.testing.assert_allclose(out["e4"][:, col], vel - alpha_f, rtol=0, atol=1e-12)

        e1, e2, e3 = out["e1"][:, col], out["e2"][:, col], out["e3"][:, col]
        theta_r = e3 + out["theta"][:, col + 1]
        np.testing.assert_allclose(ddt(theta_r), mid(alpha[:, 1] - 5 * e3), rtol=0, atol=1e-5)
        ahv, ahw, l = out["a_hat_v"][:, col], out["a_hat_w"][:, col], out["l"][:, col]
        ahv_dot = 5 * (np.abs(e1) + np.abs(e2) / l) - 5 * 0.002 * ahv
        ahw_dot = 5 * np.abs(e2) - 5 * 0.002 * ahw
        # |e1|, |e2| make a_hat' kinked at their zeros: skip stencils that straddle one.
        smooth = ~(straddles_zero(e1) | straddles_zero(e2))
        assert smooth.mean() > 0.9
        np.testing.assert_allclose(ddt(ahv)[smooth], mid(ahv_dot)[smooth], rtol=0, atol=1e-6)
        np.testing.assert_allclose(ddt(ahw)[smooth], mid(ahw_dot)[smooth], rtol=0, atol=1e-6)


@pytest.mark.slow
def test_tighter_tolerance_changes_little(short_run: dict[str, np.ndarray]) -> None:
    """Default tolerances against rtol = 1e-11 (the fixture) over the first 2 s."""
    t = short_run["time"][::20]
    base = ref.simulate_reference(t)
    tight = {k: v[::20] for k, v in short_run.items()}
    for key in ("x", "y", "theta", "l", "psi", "e1", "e2", "e3"):
        np.testing.assert_allclose(base[key], tight[key], rtol=0, atol=1e-8, err_msg=key)
    for key in ("v", "omega", "a_hat_v", "a_hat_w"):
        np.testing.assert_allclose(base[key], tight[key], rtol=0, atol=1e-6, err_msg=key)
    for key in ("tau", "rbf_out", "alpha_f", "e4"):
        scale = np.abs(tight[key]).max()
        np.testing.assert_allclose(base[key], tight[key], rtol=0, atol=1e-6 * scale, err_msg=key)


def test_piecewise_signals_and_breaks() -> None:
    for tb in (5.0, 25.0, 45.0):  # the leader profile is continuous at its breaks
        before = ref.leader_velocity(tb, tb - 1.0)
        after = ref.leader_velocity(tb)
        np.testing.assert_allclose(before, after, rtol=0, atol=1e-15)
    assert ref.leader_velocity(30.0) == (0.5, 0.2 * math.cos(3 * math.pi))
    assert ref.attack_signal("impulse", 20.0) == (0.5, 0.0)
    assert ref.attack_signal("impulse", 20.1) == (0.0, 0.0)
    assert ref.attack_signal("impulse", 20.1, 20.05) == (0.5, 0.0)  # branch chosen by piece
    assert ref.attack_signal("impulse", 40.05) == (1.0, 0.5)
    assert ref.attack_signal("impulse", 60.0) == (-1.0, -0.5)
    assert ref.attack_signal("none", 3.0) == (0.0, 0.0)
    assert ref.attack_signal("sine", 2.5) == pytest.approx((1.0, 0.0), abs=1e-15)
    assert ref.break_times("impulse", 50.0) == [5.0, 20.0, 20.1, 25.0, 40.0, 40.1, 45.0]
    assert ref.break_times("sine", 100.0) == [5.0, 25.0, 45.0]
    assert ref.wrap_angle(math.pi) == math.pi and ref.wrap_angle(-math.pi) == math.pi


def test_rbf_lattice() -> None:
    centres = ref.RBF_CENTRES
    assert centres.shape == (729, 6)
    assert len({tuple(row) for row in centres}) == 729
    k = int(np.flatnonzero(np.all(centres == 0.0, axis=1))[0])
    phi = ref.rbf_activations(np.zeros(6))
    assert phi[k] == 1.0
    np.testing.assert_allclose(np.sort(phi)[-13:-1], math.exp(-0.5))  # the 12 neighbours
    # The lattice is a product set and the Gaussian factorises over coordinates.
    X = np.array([0.3, -1.2, 0.05, 2.0, -0.7, 0.9])
    per_axis = [sum(math.exp(-((x - c) ** 2) / 2) for c in (-1, 0, 1)) for x in X]
    np.testing.assert_allclose(ref.rbf_activations(X).sum(), np.prod(per_axis), rtol=1e-13)


@pytest.mark.slow
def test_variants_before_first_pulse() -> None:
    t = np.linspace(0.0, 0.5, 11)
    impulse = ref.simulate_reference(t, attack="impulse")
    none = ref.simulate_reference(t, attack="none")
    for key in ("x", "theta", "e1", "e2", "tau"):  # no pulse before 20 s
        np.testing.assert_array_equal(impulse[key], none[key])
    frozen = ref.simulate_reference(t, compensate=False)
    assert np.all(frozen["a_hat_v"] == 0.0) and np.all(frozen["a_hat_w"] == 0.0)
    sine = ref.simulate_reference(t)
    assert np.all(sine["a_hat_v"][1:] > 0.0)
    assert np.abs(sine["e2"][-1] - none["e2"][-1]).max() > 1e-3
