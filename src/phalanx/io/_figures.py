"""Figures for a simulation result, laid out like the paper's Section 4 (Figures 3-8).

Every function takes the simulator's result ``xarray.Dataset`` (coords ``time``, ``robot``,
``wheel`` = right/left, ``channel`` = linear/angular; per-robot ``leader``, -1 for the root)
and returns a :class:`matplotlib.figure.Figure`. Nothing here simulates.

Figures are built with the object-oriented API (:class:`~matplotlib.figure.Figure`, no
``pyplot``), so the module is backend-independent and works headless: saving to PNG uses
the Agg canvas, and no global figure registry is touched (nothing to close). NaN samples
are left as gaps; for a failed run the full time span is kept and the tail after the last
finite sample is shaded, and the title carries the failure message.
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
import xarray as xr
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

__all__ = [
    "plot_attack_estimates",
    "plot_formation_errors",
    "plot_impulse_panels",
    "plot_rbf_outputs",
    "plot_torques",
    "plot_trajectories",
    "write_figures",
]

DPI = 120
SNAPSHOT_EVERY = 20.0  # s, spacing of the pose snapshots in Fig. 3
TIME_LABEL = "time [s]"


class Robot(NamedTuple):
    """One robot's id, its leader (-1 for the root), legend label and colour."""

    id: int
    leader: int
    label: str
    color: str


def _robots(ds: xr.Dataset, followers_only: bool = True) -> list[Robot]:
    """Robots of `ds` (followers only by default: ``leader >= 0``), labelled for legends.

    The colour is keyed on the robot id so a robot keeps its colour across figures.
    """
    robots = []
    for rid, lead in zip(ds["robot"].values, ds["leader"].values, strict=True):
        rid, lead = int(rid), int(lead)
        if followers_only and lead < 0:
            continue
        label = f"robot {rid} (root leader)" if lead < 0 else f"robot {rid} (follows {lead})"
        robots.append(Robot(rid, lead, label, f"C{rid % 10}"))
    return robots


def _new_figure(nrows: int, ncols: int, size: tuple[float, float]) -> tuple[Figure, np.ndarray]:
    """A constrained-layout figure with a 2-D array of axes sharing the time axis."""
    fig = Figure(figsize=size, layout="constrained")
    axes = fig.subplots(nrows, ncols, sharex=True, squeeze=False)
    return fig, axes


def _finish(
    fig: Figure, ds: xr.Dataset, what: str, extra: Sequence[Artist] = (), ncol: int = 4
) -> Figure:
    """Add the title (paper figure + scenario, failure note) and one figure legend.

    The legend collects every labelled artist of every axes (deduplicated by label) plus
    the `extra` style proxies, and sits below the axes.
    """
    title = f"{what} — {ds.attrs.get('scenario_name', 'unnamed scenario')}"
    if ds.attrs.get("status", "ok") != "ok":
        title += f"\nrun FAILED: {ds.attrs.get('failure', '') or 'no reason given'}"
    fig.suptitle(title)
    handles: dict[str, Artist] = {}
    for ax in fig.axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, handle)
    for proxy in extra:
        handles.setdefault(str(proxy.get_label()), proxy)
    if handles:
        fig.legend(
            list(handles.values()),
            list(handles.keys()),
            loc="outside lower center",
            ncol=min(ncol, len(handles)),
            fontsize="small",
        )
    return fig


def _style_proxy(label: str, linestyle: str = "-", color: str = "k") -> Line2D:
    """A legend-only line explaining a line style (not added to any axes)."""
    return Line2D([], [], color=color, linestyle=linestyle, label=label)


def _plot_followers(
    ax: Axes, ds: xr.Dataset, var: str, linestyle: str = "-", label: bool = True, **sel: Any
) -> list[Line2D]:
    """One line of `var` (optionally indexed by `sel`, e.g. ``wheel="right"``) per follower."""
    t = ds["time"].values
    lines = []
    for r in _robots(ds):
        y = ds[var].sel(robot=r.id, **sel).values
        (line,) = ax.plot(
            t, y, color=r.color, linestyle=linestyle, lw=1.2, label=r.label if label else None
        )
        lines.append(line)
    return lines


def _finite_poses(ds: xr.Dataset) -> np.ndarray:
    """Boolean mask over time: every robot's position is finite (False after a failure)."""
    xy = np.stack([ds["x"].transpose("time", "robot"), ds["y"].transpose("time", "robot")])
    return np.isfinite(xy).all(axis=(0, 2))


def _last_finite_time(ds: xr.Dataset) -> float:
    """Last time at which every robot's position is finite (NaN if never)."""
    finite = _finite_poses(ds)
    return float(ds["time"].values[finite].max()) if finite.any() else math.nan


def _label_axes(
    ax: Axes, ds: xr.Dataset, ylabel: str, panel: str | None = None, xlabel: bool = True
) -> None:
    """Style one time-series axes: y label with units, "(a)"-style caption, grid, time label.

    The full time span is always shown; after a failure the data-less tail is shaded red.
    """
    t = ds["time"].values
    t_last = _last_finite_time(ds)
    if np.isfinite(t_last) and t_last < t[-1]:
        ax.axvspan(t_last, t[-1], color="tab:red", alpha=0.08, lw=0, label="no data (run failed)")
    ax.set_xlim(t[0], t[-1])
    ax.set_ylabel(ylabel)
    if panel:
        ax.set_title(panel, fontsize="medium")
    if xlabel:
        ax.set_xlabel(TIME_LABEL)
    ax.grid(True, alpha=0.3)


def _snapshot_indices(ds: xr.Dataset, every: float) -> list[int]:
    """Time indices of the pose snapshots: t0, t0 + every, ... and the last finite sample."""
    t = ds["time"].values
    finite = _finite_poses(ds)
    if not finite.any():
        return []
    t_end = t[finite].max()
    span = t_end - t[0]
    if span <= 0:
        return [0]
    step = every if span >= 2 * every else span / 3
    wanted = list(np.arange(t[0], t_end + 1e-9, step))
    if t_end - wanted[-1] > 0.25 * step:
        wanted.append(t_end)
    valid = np.flatnonzero(finite)
    idx = [int(valid[np.argmin(np.abs(t[valid] - w))]) for w in wanted]
    return sorted(set(idx))


def _triangle(x: float, y: float, theta: float, size: float) -> np.ndarray:
    """Vertices of an isoceles triangle at (x, y) whose nose points along `theta`."""
    body = np.array([[1.0, 0.0], [-0.6, 0.55], [-0.6, -0.55]]) * size
    c, s = math.cos(theta), math.sin(theta)
    return body @ np.array([[c, s], [-s, c]]) + np.array([x, y])


def plot_trajectories(ds: xr.Dataset, snapshot_every: float = SNAPSHOT_EVERY) -> Figure:
    """Paper Fig. 3 ("Formation tracking result"): x-y paths of all robots.

    Oriented triangles mark each robot's pose at t0 and every `snapshot_every` seconds
    (plus the last finite sample); dashed grey segments join every leader-follower pair at
    those instants, showing the formation shape. Equal aspect ratio.
    """
    fig = Figure(figsize=(7.5, 7.0), layout="constrained")
    ax = fig.subplots()
    robots = _robots(ds, followers_only=False)
    x, y, th = (ds[v].transpose("time", "robot").values for v in ("x", "y", "theta"))
    col = {r.id: i for i, r in enumerate(robots)}  # robot id -> column in the arrays
    for r in robots:
        ax.plot(x[:, col[r.id]], y[:, col[r.id]], color=r.color, lw=1.3, label=r.label)

    extent = max(np.nanmax(x) - np.nanmin(x), np.nanmax(y) - np.nanmin(y), 1.0)
    snaps = _snapshot_indices(ds, snapshot_every)
    t = ds["time"].values
    links, tri_verts, tri_colors = [], [], []
    for k in snaps:
        for r in robots:
            j = col[r.id]
            if not np.isfinite([x[k, j], y[k, j], th[k, j]]).all():
                continue
            tri_verts.append(_triangle(x[k, j], y[k, j], th[k, j], 0.022 * extent))
            tri_colors.append(r.color)
            if r.leader >= 0:
                i = col[r.leader]
                seg = [(x[k, i], y[k, i]), (x[k, j], y[k, j])]
                if np.isfinite(seg).all():
                    links.append(seg)
        root = next((col[r.id] for r in robots if r.leader < 0), 0)
        if np.isfinite([x[k, root], y[k, root]]).all():
            ax.annotate(
                f"t = {t[k]:.0f} s",
                (x[k, root], y[k, root]),
                xytext=(6, 8),
                textcoords="offset points",
                fontsize="x-small",
                color="0.3",
            )
    if links:
        ax.add_collection(
            LineCollection(
                links, colors="0.45", linestyles="--", lw=0.9, label="leader-follower links"
            )
        )
    if tri_verts:
        ax.add_collection(
            PolyCollection(tri_verts, facecolors=tri_colors, edgecolors="k", lw=0.5, zorder=3)
        )
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    return _finish(fig, ds, "Fig. 3 formation tracking", ncol=3)


def plot_formation_errors(ds: xr.Dataset) -> Figure:
    """Paper Fig. 4 ("Formation errors"): (a) distance errors e1 [m], (b) angle errors e2 [rad]."""
    fig, axes = _new_figure(2, 1, (7.5, 6.5))
    for ax, var, ylabel, panel, last in (
        (axes[0, 0], "e1", "$e_{1,j}$ [m]", "(a) distance errors $e_{1,j}$", False),
        (axes[1, 0], "e2", "$e_{2,j}$ [rad]", "(b) angle errors $e_{2,j}$", True),
    ):
        _plot_followers(ax, ds, var)
        _label_axes(ax, ds, ylabel, panel, xlabel=last)
    return _finish(fig, ds, "Fig. 4 formation errors")


def plot_torques(ds: xr.Dataset) -> Figure:
    """Paper Fig. 5 ("Control torque tau_j"): (a) tau_1 (right wheel), (b) tau_2 (left wheel)."""
    fig, axes = _new_figure(2, 1, (7.5, 6.5))
    for ax, wheel, ylabel, panel, last in (
        (axes[0, 0], "right", r"$\tau_{1,j}$ [N m]", r"(a) $\tau_1$ (right wheel)", False),
        (axes[1, 0], "left", r"$\tau_{2,j}$ [N m]", r"(b) $\tau_2$ (left wheel)", True),
    ):
        _plot_followers(ax, ds, "tau", wheel=wheel)
        _label_axes(ax, ds, ylabel, panel, xlabel=last)
    return _finish(fig, ds, "Fig. 5 control torques")


def _attack_bound(ds: xr.Dataset, var: str, robot: int) -> float:
    """max_t |var| for one robot (NaN if it has no finite sample): the true attack bound."""
    a = np.abs(ds[var].sel(robot=robot).values)
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else math.nan


def plot_attack_estimates(ds: xr.Dataset) -> Figure:
    """Paper Fig. 6 ("Estimates of attack signals"): a_hat_v and a_hat_w per follower.

    Each follower's true bound max_t |attack| is drawn as a dotted horizontal line in the
    follower's colour, for reference (the estimates should settle near/above it).
    """
    fig, axes = _new_figure(2, 1, (7.5, 6.5))
    for ax, est, attack, ylabel, panel, last in (
        (axes[0, 0], "a_hat_v", "attack_v", r"$\hat a_{v,j}$ [m/s]", "(a) velocity", False),
        (axes[1, 0], "a_hat_w", "attack_w", r"$\hat a_{\omega,j}$ [rad/s]", "(b) angular", True),
    ):
        _plot_followers(ax, ds, est)
        for r in _robots(ds):
            bound = _attack_bound(ds, attack, r.id)
            if np.isfinite(bound):
                ax.axhline(bound, color=r.color, linestyle=":", lw=1.2)
        _label_axes(ax, ds, ylabel, f"{panel} attack-bound estimates", xlabel=last)
    proxies = [
        _style_proxy("estimate $\\hat a_j$ (solid)"),
        _style_proxy("true bound $\\max_t |a|$ (dotted)", ":"),
    ]
    return _finish(fig, ds, "Fig. 6 attack estimates", proxies, ncol=3)


def plot_rbf_outputs(ds: xr.Dataset) -> Figure:
    """Paper Fig. 7 ("Outputs of RBFNs"): one panel per follower.

    Solid: W_1^T Phi (channel "linear"); dashed: W_2^T Phi (channel "angular").
    """
    followers = _robots(ds)
    ncols = 2 if len(followers) > 1 else 1
    nrows = max(1, math.ceil(len(followers) / ncols))
    fig, axes = _new_figure(nrows, ncols, (9.0, 2.4 * nrows + 1.6))
    t = ds["time"].values
    flat = axes.ravel()
    for k, (ax, r) in enumerate(zip(flat, followers, strict=False)):
        out = ds["rbf_out"].sel(robot=r.id)
        ax.plot(t, out.sel(channel="linear").values, color=r.color, lw=1.2, label=r.label)
        ax.plot(t, out.sel(channel="angular").values, color=r.color, lw=1.2, linestyle="--")
        _label_axes(ax, ds, "RBFN output [N m]", r.label, xlabel=k >= len(followers) - ncols)
    for ax in flat[len(followers) :]:
        ax.set_visible(False)
    proxies = [
        _style_proxy(r"$\hat W_{1,j}^T \Phi_j$ (solid)"),
        _style_proxy(r"$\hat W_{2,j}^T \Phi_j$ (dashed)", "--"),
    ]
    return _finish(fig, ds, "Fig. 7 RBFN outputs", proxies, ncol=3)


def _pulse_times(ds: xr.Dataset, max_pulses: int = 12) -> np.ndarray:
    """Onset times of the attack pulses: where some attack turns on after all were ~zero.

    Returns an empty array for attacks that are never off (e.g. sinusoids) or that switch
    too often to be called pulses.
    """
    a = np.abs(np.stack([ds["attack_v"].values, ds["attack_w"].values]))  # (2, time, robot)
    a = np.where(np.isfinite(a), a, 0.0)
    peak = a.max(initial=0.0)
    if peak == 0.0:
        return np.array([])
    active = (a > 1e-6 * peak).any(axis=(0, 2))
    onsets = np.flatnonzero(active[1:] & ~active[:-1]) + 1
    return ds["time"].values[onsets] if 0 < onsets.size <= max_pulses else np.array([])


def plot_impulse_panels(ds: xr.Dataset) -> Figure:
    """Paper Fig. 8 ("Simulation results for impulse attack signals"): a 3x2 grid.

    e1, e2 / tau right, tau left / attack estimates (solid a_hat_v, dashed a_hat_w) and the
    applied attacks (solid attack_v, dashed attack_w). Pulse onsets are marked by thin
    vertical lines in every panel.
    """
    fig, axes = _new_figure(3, 2, (11.0, 9.0))
    _plot_followers(axes[0, 0], ds, "e1")
    _label_axes(axes[0, 0], ds, "$e_{1,j}$ [m]", "(a) distance errors", xlabel=False)
    _plot_followers(axes[0, 1], ds, "e2")
    _label_axes(axes[0, 1], ds, "$e_{2,j}$ [rad]", "(b) angle errors", xlabel=False)
    for ax, wheel, sub, panel in (
        (axes[1, 0], "right", "1", "(c) right-wheel torque"),
        (axes[1, 1], "left", "2", "(d) left-wheel torque"),
    ):
        _plot_followers(ax, ds, "tau", wheel=wheel)
        _label_axes(ax, ds, rf"$\tau_{{{sub},j}}$ [N m]", panel, xlabel=False)
    for ax, (v, w), ylabel, panel in (
        (
            axes[2, 0],
            ("a_hat_v", "a_hat_w"),
            r"$\hat a_v$ [m/s], $\hat a_\omega$ [rad/s]",
            "(e) attack-bound estimates",
        ),
        (
            axes[2, 1],
            ("attack_v", "attack_w"),
            r"$a_v$ [m/s], $a_\omega$ [rad/s]",
            "(f) applied attack signals",
        ),
    ):
        _plot_followers(ax, ds, v)
        _plot_followers(ax, ds, w, linestyle="--", label=False)
        _label_axes(ax, ds, ylabel, panel)
    pulses = _pulse_times(ds)
    for ax in axes.ravel():
        for k, tp in enumerate(pulses):
            ax.axvline(
                tp,
                color="0.5",
                lw=0.8,
                linestyle="-.",
                zorder=0,
                label="attack pulse onset" if k == 0 else None,
            )
    proxies = [
        _style_proxy("v channel (solid)"),
        _style_proxy(r"$\omega$ channel (dashed)", "--"),
    ]
    return _finish(fig, ds, "Fig. 8 impulse attacks", proxies)


FIGURES: dict[str, Callable[[xr.Dataset], Figure]] = {
    "fig3_trajectories": plot_trajectories,
    "fig4_formation_errors": plot_formation_errors,
    "fig5_torques": plot_torques,
    "fig6_attack_estimates": plot_attack_estimates,
    "fig7_rbf_outputs": plot_rbf_outputs,
}
IMPULSE_FIGURE = ("fig8_impulse", plot_impulse_panels)


def write_figures(
    ds: xr.Dataset, out_dir: str | pathlib.Path, impulse_panels: bool = False
) -> list[pathlib.Path]:
    """Write Figs. 3-7 (and Fig. 8 when `impulse_panels`) as PNGs into `out_dir`.

    Creates `out_dir`; returns the written paths in figure order. Each figure is released
    right after saving (they never enter a pyplot registry).
    """
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = list(FIGURES.items()) + ([IMPULSE_FIGURE] if impulse_panels else [])
    paths = []
    for name, make in jobs:
        fig = make(ds)
        path = out / f"{name}.png"
        fig.savefig(path, dpi=DPI)
        fig.clear()
        paths.append(path)
    return paths
