"""Tests for phalanx.plots on a synthetic result Dataset (no simulation involved)."""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest
import xarray as xr
from matplotlib.figure import Figure

from phalanx.io import _figures as plots

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
LEADERS = np.array([-1, 0, 0, 1, 2])  # paper Fig. 2: 1, 2 follow 0; 3 follows 1; 4 follows 2
N_FOLLOWERS = 4
PULSES = (20.0, 40.0, 60.0)


def _root_velocity(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Robot 0's velocities from Section 4."""
    v = np.where(t < 5, 0.25 * (1 - np.cos(np.pi * t / 5)), 0.5)
    w = np.where((t >= 25) & (t < 45), 0.2 * np.cos(2 * np.pi * t / 20), 0.0)
    return v, w


def synthetic_result(n_time: int = 200, impulse: bool = False, failed: bool = False) -> xr.Dataset:
    """A result with the simulator's layout: formation errors decaying from a bad start."""
    t = np.linspace(0.0, 70.0, n_time)
    dt = t[1] - t[0]
    n = LEADERS.size
    v0, w0 = _root_velocity(t)
    theta0 = np.pi / 4 + np.concatenate([[0.0], np.cumsum(w0[:-1] * dt)])
    x0 = np.concatenate([[0.0], np.cumsum(v0[:-1] * np.cos(theta0[:-1]) * dt)])
    y0 = np.concatenate([[0.0], np.cumsum(v0[:-1] * np.sin(theta0[:-1]) * dt)])

    shape = (n_time, n)
    x, y, theta = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    x[:, 0], y[:, 0], theta[:, 0] = x0, y0, theta0
    nan = np.full(shape, np.nan)
    per_robot = {
        k: nan.copy()
        for k in (
            "l",
            "psi",
            "phi",
            "l_d",
            "psi_d",
            "e1",
            "e2",
            "e3",
            "theta_r",
            "a_hat_v",
            "a_hat_w",
            "attack_v",
            "attack_w",
            "received_v",
            "received_w",
        )
    }
    if impulse:
        attack_v, attack_w = np.zeros(n_time), np.zeros(n_time)
        for tp, av, aw in zip(PULSES, (0.5, 1.0, -1.0), (0.0, 0.5, -0.5), strict=True):
            k = int(np.argmin(np.abs(t - tp)))
            attack_v[k], attack_w[k] = av, aw
    else:
        attack_v, attack_w = np.sin(np.pi * t / 5), np.cos(np.pi * t / 5)
    decays = {j: np.exp(-t / (1.0 + 0.5 * j)) for j in range(1, n)}  # per-follower rates
    for j in range(1, n):  # leaders precede followers, so x[:, leader] is ready
        i, decay = LEADERS[j], decays[j]
        l_d, psi_d = 3.0 * math.sqrt(2), (3 * np.pi / 4 if j % 2 else -3 * np.pi / 4)
        e1, e2 = 1.0 * decay * (-1) ** j, 0.4 * decay
        l, psi = l_d + e1, psi_d + e2
        theta[:, j] = theta[:, i] + 0.3 * decay
        x[:, j] = x[:, i] + l * np.cos(theta[:, i] + psi)
        y[:, j] = y[:, i] + l * np.sin(theta[:, i] + psi)
        values = {
            "l": l,
            "psi": psi,
            "phi": psi - 0.3 * decay,
            "l_d": np.full(n_time, l_d),
            "psi_d": np.full(n_time, psi_d),
            "e1": e1,
            "e2": e2,
            "e3": 0.3 * decay,
            "theta_r": theta[:, i],
            "a_hat_v": (1.0 + 0.1 * j) * (1 - decay),
            "a_hat_w": (1.3 - 0.1 * j) * (1 - decay),
            "attack_v": attack_v,
            "attack_w": attack_w,
            "received_v": v0 + attack_v,
            "received_w": w0 + attack_w,
        }
        for key, val in values.items():
            per_robot[key][:, j] = val

    wheel_shape, chan_shape = (n_time, n, 2), (n_time, n, 2)
    tau, tau_d = np.full(wheel_shape, np.nan), np.full(wheel_shape, np.nan)
    alpha, alpha_f, e4, rbf = (np.full(chan_shape, np.nan) for _ in range(4))
    for j, decay in decays.items():
        tau_d[:, j] = np.stack([0.7 * np.cos(1.5 * t), 1.2 * np.sin(0.5 * t)], axis=1)
        tau[:, j] = (4 + j) * decay[:, None] * [1, -1] + tau_d[:, j] + 0.3 * j
        rbf[:, j] = np.stack([np.sin(0.3 * t + j), 0.5 * np.cos(0.2 * t + j)], axis=1)
        alpha[:, j] = alpha_f[:, j] = np.stack([v0, w0], axis=1)
        e4[:, j] = 0.2 * decay[:, None]

    dims, wdims, cdims = ("time", "robot"), ("time", "robot", "wheel"), ("time", "robot", "channel")
    data = {
        "x": (dims, x),
        "y": (dims, y),
        "theta": (dims, theta),
        "v": (dims, np.tile(v0[:, None], n)),
        "omega": (dims, np.tile(w0[:, None], n)),
    }
    data |= {k: (dims, val) for k, val in per_robot.items()}
    data |= {"tau": (wdims, tau), "tau_d": (wdims, tau_d)}
    data |= {
        "alpha": (cdims, alpha),
        "alpha_f": (cdims, alpha_f),
        "e4": (cdims, e4),
        "rbf_out": (cdims, rbf),
    }
    data |= {
        "leader": ("robot", LEADERS),
        "sensor_offset": ("robot", np.where(LEADERS >= 0, 0.3, np.nan)),
    }
    ds = xr.Dataset(
        data,
        coords={
            "time": t,
            "robot": np.arange(n),
            "wheel": ["right", "left"],
            "channel": ["linear", "angular"],
        },
        attrs={
            "scenario_name": "synthetic impulse" if impulse else "synthetic",
            "status": "ok",
            "failure": "",
        },
    )
    if failed:
        cut = int(0.8 * n_time)
        for name, var in ds.data_vars.items():
            if "time" in var.dims:
                ds[name] = var.where(ds["time"] < t[cut])
        ds.attrs |= {"status": "failed", "failure": "solver step size underflow"}
    return ds


@pytest.fixture(params=["ok", "failed"])
def result(request: pytest.FixtureRequest) -> xr.Dataset:
    return synthetic_result(failed=request.param == "failed")


@pytest.fixture(params=["ok", "failed"])
def impulse_result(request: pytest.FixtureRequest) -> xr.Dataset:
    return synthetic_result(impulse=True, failed=request.param == "failed")


def _legend_texts(fig: Figure) -> list[str]:
    return [text.get_text() for legend in fig.legends for text in legend.get_texts()]


def _visible_axes(fig: Figure) -> list:
    return [ax for ax in fig.axes if ax.get_visible()]


def _check_common(fig: Figure, ds: xr.Dataset) -> None:
    assert isinstance(fig, Figure)
    texts = _legend_texts(fig)
    for label in ("robot 1 (follows 0)", "robot 3 (follows 1)", "robot 4 (follows 2)"):
        assert label in texts
    title = fig.get_suptitle()
    assert ds.attrs["scenario_name"] in title
    assert ("FAILED" in title) == (ds.attrs["status"] == "failed")
    for ax in _visible_axes(fig):
        assert ax.get_ylabel()
        assert "[" in ax.get_ylabel()  # units


def test_robot_helper_selects_and_labels_followers(result: xr.Dataset) -> None:
    followers = plots._robots(result)
    assert [r.id for r in followers] == [1, 2, 3, 4]
    assert [r.label for r in followers][2] == "robot 3 (follows 1)"
    everyone = plots._robots(result, followers_only=False)
    assert everyone[0].label == "robot 0 (root leader)"


def test_trajectories(result: xr.Dataset) -> None:
    fig = plots.trajectories(result)
    _check_common(fig, result)
    (ax,) = fig.axes
    assert len(ax.lines) == LEADERS.size
    assert "robot 0 (root leader)" in _legend_texts(fig)
    assert ax.get_aspect() == 1.0
    assert ax.get_xlabel() == "x [m]"
    links, triangles = ax.collections
    n_snaps = len(plots._snapshot_indices(result, plots.SNAPSHOT_EVERY))
    assert n_snaps >= 3
    assert len(links.get_segments()) == n_snaps * N_FOLLOWERS
    assert len(triangles.get_paths()) == n_snaps * LEADERS.size


@pytest.mark.parametrize(
    ("func", "n_axes"),
    [(plots.formation_errors, 2), (plots.torques, 2)],
)
def test_two_panel_time_series(result: xr.Dataset, func, n_axes: int) -> None:
    fig = func(result)
    _check_common(fig, result)
    assert len(fig.axes) == n_axes
    for ax in fig.axes:
        assert len(ax.lines) == N_FOLLOWERS
    assert fig.axes[-1].get_xlabel() == "time [s]"


def test_attack_estimates_draw_bounds(result: xr.Dataset) -> None:
    fig = plots.attack_estimates(result)
    _check_common(fig, result)
    assert len(fig.axes) == 2
    for ax in fig.axes:
        assert len(ax.lines) == 2 * N_FOLLOWERS  # estimate + dotted bound per follower
        bounds = [ln for ln in ax.lines if ln.get_linestyle() == ":"]
        assert len(bounds) == N_FOLLOWERS
        assert all(np.allclose(ln.get_ydata(), bounds[0].get_ydata()) for ln in bounds)
    # sin(pi t/5) sampled: its bound is ~1
    assert np.isclose(plots._attack_bound(result, "attack_v", 1), 1.0, atol=0.02)


def test_rbf_outputs_one_panel_per_follower(result: xr.Dataset) -> None:
    fig = plots.rbf_outputs(result)
    _check_common(fig, result)
    axes = _visible_axes(fig)
    assert len(axes) == N_FOLLOWERS
    assert [ax.get_title() for ax in axes] == [r.label for r in plots._robots(result)]
    for ax in axes:
        solid, dashed = ax.lines
        assert (solid.get_linestyle(), dashed.get_linestyle()) == ("-", "--")


def test_rbf_outputs_hides_spare_panel() -> None:
    ds = synthetic_result().sel(robot=[0, 1, 2, 3])
    fig = plots.rbf_outputs(ds)
    assert len(fig.axes) == 4
    assert len(_visible_axes(fig)) == 3


def test_impulse_panels_mark_pulses(impulse_result: xr.Dataset) -> None:
    fig = plots.impulse_attacks(impulse_result)
    _check_common(fig, impulse_result)
    assert len(fig.axes) == 8  # six panels, (e) and (f) with a twin axis for rad/s
    pulses = plots._pulse_times(impulse_result)
    # the failed run ends at t = 56 s, before the third pulse
    expected = PULSES if impulse_result.attrs["status"] == "ok" else PULSES[:2]
    np.testing.assert_allclose(pulses, expected, atol=0.2)
    panels, twins = fig.axes[:6], fig.axes[6:]
    assert [len(ax.lines) for ax in panels] == [N_FOLLOWERS + len(expected)] * 6
    assert [len(ax.lines) for ax in twins] == [N_FOLLOWERS] * 2  # the omega channel
    assert "attack pulse onset" in _legend_texts(fig)


def test_impulse_panels_without_pulses(result: xr.Dataset) -> None:
    """A sinusoidal attack is never off: no pulse markers."""
    assert plots._pulse_times(result).size == 0
    fig = plots.impulse_attacks(result)
    assert [len(ax.lines) for ax in fig.axes] == [4] * 8


def test_all_nan_followers_do_not_crash() -> None:
    ds = synthetic_result()
    for name in ("e1", "a_hat_v", "attack_v", "attack_w"):
        ds[name] = ds[name] * np.nan
    for func in (*plots.FIGURES.values(), plots.impulse_attacks):
        assert isinstance(func(ds), Figure)
    assert len(plots.attack_estimates(ds).axes[0].lines) == N_FOLLOWERS  # no bounds


def _check_pngs(paths: list[pathlib.Path], names: list[str]) -> None:
    assert [p.name for p in paths] == names
    for path in paths:
        data = path.read_bytes()
        assert data.startswith(PNG_SIGNATURE)
        assert len(data) > 10_000


@pytest.mark.parametrize("impulse_panels", [False, True])
def test_write_figures(tmp_path: pathlib.Path, impulse_panels: bool) -> None:
    ds = synthetic_result(impulse=impulse_panels, failed=impulse_panels)
    out = tmp_path / "nested" / "figs"
    paths = plots.write_figures(ds, out, impulse_panels=impulse_panels)
    names = [f"{name}.png" for name in plots.FIGURES]
    if impulse_panels:
        names.append("fig8_impulse.png")
    _check_pngs(paths, names)
    assert sorted(p.name for p in out.iterdir()) == sorted(names)


def test_failed_run_keeps_full_time_axis_and_shades_tail() -> None:
    ds = synthetic_result(failed=True)
    t = ds["time"].values
    fig = plots.formation_errors(ds)
    for ax in fig.axes:
        assert ax.get_xlim() == pytest.approx((t[0], t[-1]))
        (shade,) = ax.patches
        assert shade.get_label() == "no data (run failed)"
    assert "no data (run failed)" in _legend_texts(fig)
    assert plots._last_finite_time(ds) == pytest.approx(t[int(0.8 * t.size) - 1])
    assert not synthetic_result().pipe(plots.torques).axes[0].patches
