"""Overlay figures of several results of the same scenario, one per controller (`phalanx
compare`). Like io/_figures.py: object-oriented matplotlib (no pyplot), reads results, never
simulates, returns the Figure; `ax=None` draws a new figure, or `ax` is a (rows, followers)
array of Axes (one Axes for the trajectories). Each controller keeps one colour in every figure.
"""

from __future__ import annotations

import pathlib
from collections.abc import Mapping
from typing import cast

import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from .._errors import PlotError

DPI = 110
COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink")


def _colors(results: Mapping[str, xr.Dataset]) -> dict[str, str]:
    return {name: COLORS[k % len(COLORS)] for k, name in enumerate(results)}


def _followers(ds: xr.Dataset) -> list[int]:
    return [int(r) for r in ds.robot.values[ds.leader.values >= 0]]


def _grid(results, rows: list[tuple[str, str | None, str]], title: str, ax=None) -> Figure:
    """rows: (variable, wheel or None, y label); one column per follower."""
    first = next(iter(results.values()))
    fol = _followers(first)
    if ax is None:
        fig = Figure(figsize=(3.2 * len(fol) + 1, 2.4 * len(rows) + 0.8), layout="constrained")
        axes = np.atleast_2d(fig.subplots(len(rows), len(fol), sharex=True, squeeze=False))
    else:
        axes = np.asarray(ax, dtype=object).reshape(-1)
        if axes.size != len(rows) * len(fol) or not all(isinstance(a, Axes) for a in axes):
            raise PlotError(
                f"{title}: ax must be None or {len(rows)} x {len(fol)} Axes (rows x followers)"
            )
        axes = axes.reshape(len(rows), len(fol))
        fig = axes[0, 0].get_figure()
    colors = _colors(results)
    for c, rid in enumerate(fol):
        for r, (var, wheel, ylabel) in enumerate(rows):
            ax = axes[r, c]
            for name, ds in results.items():
                da = ds[var].sel(robot=rid)
                if wheel is not None:
                    da = da.sel(wheel=wheel)
                ax.plot(ds.time, da, color=colors[name], lw=0.9, label=name)
            ax.grid(True, alpha=0.3)
            if r == 0:
                ax.set_title(f"follower {rid} (leader {int(first.leader.sel(robot=rid))})")
            if c == 0:
                ax.set_ylabel(ylabel)
            if r == len(rows) - 1:
                ax.set_xlabel("time [s]")
    axes[0, 0].legend(fontsize="x-small")
    if ax is None:
        fig.suptitle(title)
    return fig


def compare_errors(results: Mapping[str, xr.Dataset], ax=None) -> Figure:
    """e1 (eq. 7) and e2 (eq. 8) of every follower, one line per controller."""
    return _grid(
        results, [("e1", None, "$e_1$ [m]"), ("e2", None, "$e_2$ [rad]")], "formation errors", ax
    )


def compare_torques(results: Mapping[str, xr.Dataset], ax=None) -> Figure:
    """Wheel torques (right, left) of every follower, one line per controller."""
    return _grid(
        results,
        [("tau", "right", r"$\tau_{right}$ [N m]"), ("tau", "left", r"$\tau_{left}$ [N m]")],
        "control torques",
        ax,
    )


def compare_velocities(results: Mapping[str, xr.Dataset], ax=None) -> Figure:
    """Follower velocities v, omega (where chattering shows first)."""
    return _grid(
        results, [("v", None, "v [m/s]"), ("omega", None, r"$\omega$ [rad/s]")], "velocities", ax
    )


def compare_trajectories(results: Mapping[str, xr.Dataset], ax: Axes | None = None) -> Figure:
    """x-y paths: the leader (black) and every follower, one colour per controller."""
    if ax is None:
        fig = Figure(figsize=(8, 7), layout="constrained")
        ax = fig.subplots()
    elif not isinstance(ax, Axes):
        raise PlotError(f"compare_trajectories: ax must be None or one Axes, got {ax!r}")
    fig = cast(Figure, ax.get_figure())  # stubs: also a SubFigure, or None off any figure
    colors = _colors(results)
    first = next(iter(results.values()))
    root = int(first.robot.values[first.leader.values < 0][0])
    ax.plot(first.x.sel(robot=root), first.y.sel(robot=root), color="k", lw=1.5, label="leader")
    for name, ds in results.items():
        for k, rid in enumerate(_followers(ds)):
            ax.plot(
                ds.x.sel(robot=rid),
                ds.y.sel(robot=rid),
                color=colors[name],
                lw=0.9,
                label=name if k == 0 else None,
            )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title("trajectories")
    return fig


def compare_attack_estimates(results: Mapping[str, xr.Dataset], ax=None) -> Figure | None:
    """a_hat_v, a_hat_w (eq. 18) of the controllers that estimate them, against the true
    bound max_t |a|; None if no controller has an estimate."""
    with_est = {n: ds for n, ds in results.items() if np.isfinite(ds.a_hat_v.values).any()}
    if not with_est:
        return None
    fig = _grid(
        with_est,
        [("a_hat_v", None, r"$\hat a_v$ [m/s]"), ("a_hat_w", None, r"$\hat a_\omega$ [rad/s]")],
        "attack-bound estimates (dotted: true bound max |a|)",
        ax,
    )
    ds = next(iter(with_est.values()))
    axes = np.asarray(fig.axes if ax is None else ax, dtype=object).reshape(2, -1)
    for c, rid in enumerate(_followers(ds)):
        for r, var in enumerate(("attack_v", "attack_w")):
            bound = float(np.abs(ds[var].sel(robot=rid)).max())
            axes[r, c].axhline(bound, color="k", ls=":", lw=1)
    return fig


FIGURES = {
    "errors": compare_errors,
    "torques": compare_torques,
    "velocities": compare_velocities,
    "trajectories": compare_trajectories,
    "attack_estimates": compare_attack_estimates,
}


def write_compare_figures(
    results: Mapping[str, xr.Dataset], out_dir: str | pathlib.Path
) -> list[pathlib.Path]:
    """Write every overlay figure as `compare_<name>.png`; returns the paths written."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, make in FIGURES.items():
        fig = make(results)
        if fig is None:
            continue
        path = out / f"compare_{name}.png"
        fig.savefig(path, dpi=DPI)
        fig.clear()
        paths.append(path)
    return paths
