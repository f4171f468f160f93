"""Overlay figures of several results of the same scenario, one per controller (`phalanx
compare`). Like io/_figures.py: object-oriented matplotlib (no pyplot), reads results, never
simulates, returns the Figure; `ax=None` draws a new figure, or `ax` is a (rows, followers)
array of Axes (one Axes for the trajectories). Each controller keeps one colour in every figure,
and one line style too, so the overlays read in grayscale. `options` (a FigureOptions) set the
look of a new figure as in io/_figures.py: screen by default here, paper by default when
written with `write_compare_figures`.
"""

from __future__ import annotations

import pathlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.typing import LineStyleType

from .._errors import PlotError
from ._figures import (
    COLUMN_WIDTH,
    PAGE_WIDTH,
    SCREEN,
    FigureOptions,
    _figure_of,
    _new_style,
    save_figure,
    style_context,
    wheel_torque_name,
)

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink")
LINESTYLES: tuple[LineStyleType, ...] = ("-", "--", "-.", ":")
Results = Mapping[str, xr.Dataset]
Variable = str | Callable[[xr.Dataset], str]  # a name, or the name to read in each result


def _styles(results: Results) -> dict[str, dict[str, Any]]:
    """Colour and line style of each controller, by its position in `results`."""
    return {
        name: {"color": COLORS[k % len(COLORS)], "linestyle": LINESTYLES[k % len(LINESTYLES)]}
        for k, name in enumerate(results)
    }


def _followers(ds: xr.Dataset) -> list[int]:
    return [int(r) for r in ds.robot.values[ds.leader.values >= 0]]


def _grid_axes(
    n_rows: int, n_cols: int, title: str, ax: Any, options: FigureOptions
) -> tuple[Figure, np.ndarray]:
    """A new (rows, followers) grid (both journal columns wide in the paper style), or `ax`."""
    if ax is None:
        size = (
            (PAGE_WIDTH, 1.8 * n_rows + 0.7)
            if options.paper
            else (3.2 * n_cols + 1, 2.4 * n_rows + 0.8)
        )
        fig = Figure(figsize=size, layout="constrained")
        return fig, fig.subplots(n_rows, n_cols, sharex=True, squeeze=False)
    flat = np.asarray(ax, dtype=object).reshape(-1)
    if flat.size != n_rows * n_cols or not all(isinstance(a, Axes) for a in flat):
        raise PlotError(f"{title}: ax must be None or {n_rows} x {n_cols} Axes (rows x followers)")
    axes = flat.reshape(n_rows, n_cols)
    return _figure_of(axes[0, 0]), axes


def _grid(
    results: Results,
    rows: Sequence[tuple[Variable, str | None, str]],
    title: str,
    ax: Any = None,
    options: FigureOptions | None = None,
) -> Figure:
    """rows: (variable, wheel or None, y label); one column per follower. A wheel row of a
    result with a torque limit draws +-limit dashed in that controller's colour."""
    opts = options or SCREEN
    first = next(iter(results.values()))
    fol = _followers(first)
    with _new_style(options, ax):
        fig, axes = _grid_axes(len(rows), len(fol), title, ax, opts)
        styles = _styles(results)
        for c, rid in enumerate(fol):
            for r, (var, wheel, ylabel) in enumerate(rows):
                a = axes[r, c]
                for name, ds in results.items():
                    da = ds[var if isinstance(var, str) else var(ds)].sel(robot=rid)
                    if wheel is not None:
                        da = da.sel(wheel=wheel)
                    a.plot(ds.time, da, lw=0.9, label=name, **styles[name])
                    if wheel is not None and "torque_limit" in ds:
                        _limit_lines(a, float(ds.torque_limit.sel(robot=rid)), styles[name])
                a.grid(True, alpha=0.3)
                if r == 0:
                    a.set_title(f"follower {rid} (leader {int(first.leader.sel(robot=rid))})")
                if c == 0:
                    a.set_ylabel(ylabel)
                if r == len(rows) - 1:
                    a.set_xlabel("time [s]")
        axes[0, 0].legend(fontsize="x-small")
        if ax is None and opts.show_titles:
            fig.suptitle(title)
    return fig


def compare_errors(results: Results, ax=None, *, options: FigureOptions | None = None) -> Figure:
    """e1 (eq. 7) and e2 (eq. 8) of every follower, one line per controller."""
    rows = [("e1", None, "$e_1$ [m]"), ("e2", None, "$e_2$ [rad]")]
    return _grid(results, rows, "formation errors", ax, options)


def _limit_lines(a: Axes, limit: float, style: dict[str, Any]) -> None:
    if np.isfinite(limit):
        for sign in (1.0, -1.0):
            a.axhline(sign * limit, color=style["color"], ls="--", lw=0.7, alpha=0.8)


def compare_torques(results: Results, ax=None, *, options: FigureOptions | None = None) -> Figure:
    """Wheel torques (right, left) of every follower, one line per controller: what reached
    the wheels (`tau_applied`, after the torque limit and motor lag) where a result recorded
    it, else the command, which is then the same; a torque limit dashed."""
    applied = any("tau_applied" in ds for ds in results.values())
    rows = [
        (wheel_torque_name, "right", r"$\tau_{right}$ [N m]"),
        (wheel_torque_name, "left", r"$\tau_{left}$ [N m]"),
    ]
    title = "torques at the wheels" if applied else "control torques"
    return _grid(results, rows, title, ax, options)


def compare_velocities(
    results: Results, ax=None, *, options: FigureOptions | None = None
) -> Figure:
    """Follower velocities v, omega (where chattering shows first)."""
    rows = [("v", None, "v [m/s]"), ("omega", None, r"$\omega$ [rad/s]")]
    return _grid(results, rows, "velocities", ax, options)


def compare_trajectories(
    results: Results, ax: Axes | None = None, *, options: FigureOptions | None = None
) -> Figure:
    """x-y paths: the leader (black) and every follower, one colour and line style per
    controller. The "trajectories" title is left out of a new figure in the paper style."""
    opts = options or SCREEN
    with _new_style(options, ax):
        if ax is None:
            size = (COLUMN_WIDTH, 3.6) if opts.paper else (8.0, 7.0)
            target = Figure(figsize=size, layout="constrained").subplots()
        elif isinstance(ax, Axes):
            target = ax
        else:
            raise PlotError(f"compare_trajectories: ax must be None or one Axes, got {ax!r}")
        _draw_paths(target, results)
        if ax is not None or opts.show_titles:
            target.set_title("trajectories")
    return _figure_of(target)


def _draw_paths(ax: Axes, results: Results) -> None:
    styles = _styles(results)
    first = next(iter(results.values()))
    root = int(first.robot.values[first.leader.values < 0][0])
    ax.plot(first.x.sel(robot=root), first.y.sel(robot=root), color="k", lw=1.5, label="leader")
    for name, ds in results.items():
        for k, rid in enumerate(_followers(ds)):
            ax.plot(
                ds.x.sel(robot=rid),
                ds.y.sel(robot=rid),
                lw=0.9,
                label=name if k == 0 else None,
                **styles[name],
            )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")


def compare_attack_estimates(
    results: Results, ax=None, *, options: FigureOptions | None = None
) -> Figure | None:
    """a_hat_v, a_hat_w (eq. 18) of the controllers that estimate them, against the true
    bound max_t |a|; None if no controller has an estimate."""
    with_est = {n: ds for n, ds in results.items() if np.isfinite(ds.a_hat_v.values).any()}
    if not with_est:
        return None
    rows = [("a_hat_v", None, r"$\hat a_v$ [m/s]"), ("a_hat_w", None, r"$\hat a_\omega$ [rad/s]")]
    title = "attack-bound estimates (dotted: true bound max |a|)"
    fig = _grid(with_est, rows, title, ax, options)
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
    results: Results, out_dir: str | pathlib.Path, *, options: FigureOptions | None = None
) -> list[pathlib.Path]:
    """Write every overlay figure as `compare_<name>.<format>` as `options` say (default
    ``FigureOptions()``: PNG, 120 dpi, paper style); returns the paths written."""
    opts = options or FigureOptions()
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    with style_context(opts):  # around the saving too: the PDF/SVG font types are read then
        for name, make in FIGURES.items():
            fig = make(results, options=opts)
            if fig is None:
                continue
            path = out / f"compare_{name}.{opts.format}"
            save_figure(fig, path, opts)
            fig.clear()
            paths.append(path)
    return paths
