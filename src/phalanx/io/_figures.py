"""Figures for a simulation result, laid out like the paper's Section 4 (Figures 3-8).

Every function takes the simulator's result ``xarray.Dataset`` (coords ``time``, ``robot``,
``wheel`` = right/left, ``channel`` = linear/angular; per-robot ``leader``, -1 for the root)
and ``ax=``, and returns the :class:`matplotlib.figure.Figure` it drew on. Nothing here
simulates.

``ax=None`` draws the paper's layout in a new figure (one legend below; a title on screen).
``ax`` may instead be one Axes per panel (a sequence), or a single Axes for a figure of several
panels, which then overlays them, told apart by line style (solid, dashed, dotted; a legend
explains).

The look of a new figure is a :class:`FigureOptions`: "screen" (the default of the figure
functions: large, the user's own rcParams, "Fig. N — scenario" title) or "paper" (the default of
`write_figures`: journal column widths, serif, print-sized fonts, no title unless asked). The
paper style is applied with ``matplotlib.rc_context`` around the drawing (and the saving), so the
caller's global rcParams never change.

Figures are built with the object-oriented API (:class:`~matplotlib.figure.Figure`, no
``pyplot``), so the module is backend-independent and works headless: saving uses the Agg,
PDF or SVG canvas, and no global figure registry is touched (nothing to close). NaN samples
are left as gaps; for a failed run the full time span is kept and the tail after the last
finite sample is shaded, and the title carries the failure message.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import numbers
import pathlib
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Literal, NamedTuple, Protocol, cast, get_args

import matplotlib as mpl
import numpy as np
import xarray as xr
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.typing import LineStyleType, RcKeyType

from .._errors import PlotError
from ._obstacle_art import draw_contacts, draw_obstacles

__all__ = [
    "FigureOptions",
    "attack_estimates",
    "formation_errors",
    "impulse_attacks",
    "rbf_outputs",
    "torques",
    "trajectories",
    "write_figures",
]

DPI = 120
FigureFormat = Literal["png", "pdf", "svg"]
FigureStyle = Literal["paper", "screen"]


@dataclasses.dataclass(frozen=True)
class FigureOptions:
    """How figures look and are saved (`write_figures`, `write_compare_figures`, and the
    `options=` of every figure function).

    format: file type and extension of the written figures; dpi: resolution of PNGs (and of
    any rasterised part of a PDF/SVG); style: "paper" (one journal column, 3.5 in, for figures
    of one or two stacked panels and both columns, 7.16 in, for grids; serif; 8-9 pt text; no
    baked-in title) or "screen" (today's large sans-serif figures with their "Fig. N —
    scenario" title); titles: keep that title in the paper style too. Invalid values raise
    :class:`~phalanx.PlotError`.
    """

    format: FigureFormat = "png"
    dpi: int = DPI
    style: FigureStyle = "paper"
    titles: bool = False

    def __post_init__(self) -> None:
        _check_choice("format", self.format, get_args(FigureFormat))
        _check_choice("style", self.style, get_args(FigureStyle))
        # bool is an Integral too, but dpi=True is a mistake, not 1 dot per inch
        dpi = self.dpi
        if isinstance(dpi, bool) or not isinstance(dpi, numbers.Integral) or not 10 <= dpi <= 2400:
            raise PlotError(f"figure dpi must be a whole number from 10 to 2400; got {dpi!r}")
        object.__setattr__(self, "dpi", int(dpi))  # a NumPy integer becomes a plain int
        if not isinstance(self.titles, bool):
            raise PlotError(f"figure titles must be True or False; got {self.titles!r}")

    @property
    def paper(self) -> bool:
        return self.style == "paper"

    @property
    def show_titles(self) -> bool:
        """Whether a new figure carries its "Fig. N — scenario" title (always on screen)."""
        return not self.paper or self.titles


def _check_choice(name: str, value: object, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise PlotError(f"figure {name} must be one of {', '.join(allowed)}; got {value!r}")


SCREEN = FigureOptions(style="screen")  # the figure functions' default: today's look
COLUMN_WIDTH = 3.5  # in: one column of a two-column journal page
PAGE_WIDTH = 7.16  # in: both columns (the text width of IEEE/Elsevier two-column pages)
# print-sized text: 9 pt body, tick labels 8 pt; legends use "small" (~7.8 pt)
PAPER_RC: dict[RcKeyType, Any] = {
    "font.family": "serif",
    # Times-like first; STIX and DejaVu Serif ship with matplotlib, so one is always found
    "font.serif": ["Times New Roman", "Times", "Nimbus Roman", "STIXGeneral", "DejaVu Serif"],
    "mathtext.fontset": "stix",
    "font.size": 9.0,
    "axes.titlesize": 9.0,
    "axes.labelsize": 9.0,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "legend.fontsize": 8.0,
    "axes.linewidth": 0.6,
    "grid.linewidth": 0.5,
    "lines.linewidth": 1.0,
    "lines.markersize": 3.5,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "pdf.fonttype": 42,  # embed TrueType (journals reject Type 3 fonts)
    "svg.fonttype": "none",  # keep text as text, editable
}
# no creation date in PDF/SVG files: the same result writes the same bytes
_METADATA: dict[str, dict[str, Any]] = {"png": {}, "pdf": {"CreationDate": None},
                                        "svg": {"Date": None}}  # fmt: skip


@contextlib.contextmanager
def style_context(options: FigureOptions) -> Iterator[None]:
    """The rcParams of `options`' style, scoped to the block (screen: the caller's own)."""
    if options.paper:
        with mpl.rc_context(PAPER_RC):
            yield
    else:
        yield


def _new_style(options: FigureOptions | None, ax: object) -> contextlib.AbstractContextManager:
    """The style for drawing a new figure (`ax` None); the caller's axes keep their own look."""
    return style_context(options or SCREEN) if ax is None else contextlib.nullcontext()


def _size(
    options: FigureOptions, screen: tuple[float, float], paper: tuple[float, float]
) -> tuple[float, float]:
    return paper if options.paper else screen


def save_figure(fig: Figure, path: pathlib.Path, options: FigureOptions) -> None:
    """Save `fig` as `options` say (inside `style_context`: the font types are read here),
    atomically (io/_atomic.py: a full disk or a kill never leaves half a figure)."""
    from ._atomic import atomic_file

    with mpl.rc_context({"svg.hashsalt": "phalanx"}), atomic_file(path) as f:
        # SVG element ids from content, not uuid
        fig.savefig(f, dpi=options.dpi, format=options.format, metadata=_METADATA[options.format])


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
    fig: Figure,
    ds: xr.Dataset,
    what: str,
    options: FigureOptions,
    extra: Sequence[Artist] = (),
    ncol: int = 4,
) -> Figure:
    """Add the title (paper figure + scenario, failure note) if `options` want one, and one
    figure legend.

    The legend collects every labelled artist of every axes (deduplicated by label) plus
    the `extra` style proxies, and sits below the axes, in as many columns as fit the width.
    """
    if options.show_titles:
        title = f"{what} — {ds.attrs.get('scenario_name', 'unnamed scenario')}"
        if ds.attrs.get("status", "ok") != "ok":
            title += f"\nrun FAILED: {ds.attrs.get('failure', '') or 'no reason given'}"
        fig.suptitle(title)
    ncol = min(ncol, max(1, int(fig.get_figwidth() / 1.7)))  # ~1.7 in per "robot j (...)"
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


def _figure_of(ax: Axes) -> Figure:
    """The figure `ax` is drawn on. Typed as a Figure: matplotlib's stubs also allow a SubFigure
    (an Axes of a subfigure, which draws and saves alike) and None (an Axes on no figure)."""
    return cast(Figure, ax.get_figure())


def _style_proxy(label: str, linestyle: LineStyleType = "-", color: str = "k") -> Line2D:
    """A legend-only line explaining a line style (not added to any axes)."""
    return Line2D([], [], color=color, linestyle=linestyle, label=label)


# per-follower line styles and markers, for lines that lie on top of each other (Fig. 4):
# followers stay apart in grayscale and where their colours overlap
FOLLOWER_LINESTYLES: tuple[LineStyleType, ...] = ("-", "--", "-.", ":")
FOLLOWER_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
MARK_STEP = 0.12  # fraction of a line's length between its markers


def _follower_style(k: int, n: int, linestyle: LineStyleType | None) -> dict[str, Any]:
    """Line style and sparse markers of the k-th of n followers; a given `linestyle` (the
    panel's, in an overlay) wins over the follower's own. Markers are staggered along the
    lines so that coinciding lines show every follower's marker."""
    return {
        "linestyle": FOLLOWER_LINESTYLES[k % len(FOLLOWER_LINESTYLES)]
        if linestyle is None
        else linestyle,
        "marker": FOLLOWER_MARKERS[k % len(FOLLOWER_MARKERS)],
        "markevery": (MARK_STEP * k / max(n, 1), MARK_STEP),
        "markersize": 3.5,
        "markeredgewidth": 0.6,
    }


def _plot_followers(
    ax: Axes,
    ds: xr.Dataset,
    var: str,
    linestyle: LineStyleType | None = None,
    label: bool = True,
    distinct: bool = False,
    **sel: Any,
) -> list[Line2D]:
    """One line of `var` (optionally indexed by `sel`, e.g. ``wheel="right"``) per follower.

    `linestyle` None: solid, or with `distinct` each follower's own style and marker."""
    t = ds["time"].values
    robots = _robots(ds)
    lines = []
    for k, r in enumerate(robots):
        y = ds[var].sel(robot=r.id, **sel).values
        style = (
            _follower_style(k, len(robots), linestyle)
            if distinct
            else {"linestyle": linestyle or "-"}
        )
        (line,) = ax.plot(t, y, color=r.color, lw=1.2, label=r.label if label else None, **style)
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
    if t[-1] > t[0]:  # a run that failed at its first sample has one time: leave the default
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


# ------------------------------------------------------------------ panels and `ax=`
# the panels of an overlay (one Axes for several panels)
STYLES: tuple[Literal["-", "--", ":", "-."], ...] = ("-", "--", ":", "-.")


Draw = Callable[[Axes, xr.Dataset, LineStyleType | None, bool], None]


class Panel(NamedTuple):
    """One panel of a figure: `draw(ax, ds, linestyle, label)` draws its lines (robot labels
    on the lines when `label`; `linestyle` is the overlay's style of the panel, None in a
    panel of its own), with its y label and caption."""

    draw: Draw
    ylabel: str
    caption: str
    short: str  # what the panel shows, in an overlay's y label and legend


AxesArg = Axes | Sequence[Axes] | np.ndarray | None


def _target_axes(ax: AxesArg, n: int, name: str) -> tuple[list[Axes], bool]:
    """(the axes to draw the n panels on, whether they are overlaid on one Axes)."""
    if isinstance(ax, Axes):
        return [ax] * n, n > 1
    axes = list(np.ravel(np.asarray(ax, dtype=object)))
    if len(axes) != n or not all(isinstance(a, Axes) for a in axes):
        raise PlotError(
            f"{name}: ax must be None, one matplotlib Axes or {n} Axes (one per panel); "
            f"got {type(ax).__name__} of {len(axes)}"
        )
    return axes, False


def _draw(
    ds: xr.Dataset,
    panels: Sequence[Panel],
    ax: AxesArg,
    name: str,
    what: str,
    layout: tuple[int, int],
    size: tuple[float, float],
    options: FigureOptions,
    extra: Sequence[Artist] = (),
    ncol: int = 4,
) -> Figure:
    """Draw `panels`: in a new figure with the paper's layout (ax None), or on the given axes."""
    if ax is None:
        fig, grid = _new_figure(*layout, size)
        flat = grid.ravel()
        for k, (a, p) in enumerate(zip(flat, panels, strict=False)):
            p.draw(a, ds, None, True)
            last_row = k >= len(panels) - layout[1]
            _label_axes(a, ds, p.ylabel, p.caption, xlabel=last_row)
        for a in flat[len(panels) :]:
            a.set_visible(False)
        return _finish(fig, ds, what, options, extra, ncol=ncol)
    axes, overlay = _target_axes(ax, len(panels), name)
    if overlay:
        styles = [STYLES[k % len(STYLES)] for k in range(len(panels))]
        names = [f"{p.short} ({_STYLE_NAMES[s]})" for p, s in zip(panels, styles, strict=True)]
        for k, (p, s) in enumerate(zip(panels, styles, strict=True)):
            p.draw(axes[0], ds, s, k == 0)
        _label_axes(axes[0], ds, ", ".join(names))
        proxies = [_style_proxy(n, s) for n, s in zip(names, styles, strict=True)]
        handles = axes[0].get_legend_handles_labels()[0]
        axes[0].legend(handles=[*handles, *proxies], fontsize="small")
    else:
        for a, p in zip(axes, panels, strict=True):
            p.draw(a, ds, None, True)
            _label_axes(a, ds, p.ylabel, p.caption)
        axes[0].legend(fontsize="small")
    return _figure_of(axes[0])


_STYLE_NAMES = {"-": "solid", "--": "dashed", ":": "dotted", "-.": "dash-dot"}


def _followers_of(var: str, distinct: bool = False, **sel: Any) -> Draw:
    def draw(ax: Axes, ds: xr.Dataset, linestyle: LineStyleType | None, label: bool) -> None:
        _plot_followers(ax, ds, var, linestyle=linestyle, label=label, distinct=distinct, **sel)

    return draw


# ------------------------------------------------------------------ the paper's figures
def trajectories(
    ds: xr.Dataset,
    ax: Axes | None = None,
    snapshot_every: float = SNAPSHOT_EVERY,
    *,
    options: FigureOptions | None = None,
) -> Figure:
    """Paper Fig. 3 ("Formation tracking result"): x-y paths of all robots.

    Oriented triangles mark each robot's pose at t0 and every `snapshot_every` seconds
    (plus the last finite sample); dashed grey segments join every leader-follower pair at
    those instants, showing the formation shape. Equal aspect ratio. `options`: the look of
    a new figure (``ax=None``; default: screen).
    """
    opts = options or SCREEN
    with _new_style(options, ax):
        if ax is None:
            fig = Figure(figsize=_size(opts, (7.5, 7.0), (COLUMN_WIDTH, 3.9)), layout="constrained")
            target = fig.subplots()
        elif isinstance(ax, Axes):
            target = ax
        else:
            raise PlotError(f"trajectories: ax must be None or one matplotlib Axes, got {ax!r}")
        _draw_trajectories(target, ds, snapshot_every)
        if ax is None:
            return _finish(fig, ds, "Fig. 3 formation tracking", opts, ncol=3)
        target.legend(fontsize="small")
        return _figure_of(target)


def _draw_trajectories(ax: Axes, ds: xr.Dataset, snapshot_every: float) -> None:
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
    draw_obstacles(ax, ds)
    draw_contacts(ax, ds)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)


def _two_panels(
    ds: xr.Dataset,
    panels: Sequence[Panel],
    ax: AxesArg,
    name: str,
    what: str,
    options: FigureOptions | None,
    extra: Sequence[Artist] = (),
    ncol: int = 4,
) -> Figure:
    """Two stacked panels: one journal column wide in the paper style."""
    opts = options or SCREEN
    with _new_style(options, ax):
        size = _size(opts, (7.5, 6.5), (COLUMN_WIDTH, 4.4))
        return _draw(ds, panels, ax, name, what, (2, 1), size, opts, extra, ncol=ncol)


def formation_errors(
    ds: xr.Dataset, ax: AxesArg = None, *, options: FigureOptions | None = None
) -> Figure:
    """Paper Fig. 4 ("Formation errors"): (a) distance errors e1 [m], (b) angle errors e2 [rad].

    The errors of all followers converge onto each other, so besides its colour each follower
    has its own line style and markers (readable in grayscale). `options`: the look of a new
    figure (``ax=None``; default: screen).
    """
    panels = [
        Panel(_followers_of("e1", distinct=True), "$e_{1,j}$ [m]",
              "(a) distance errors $e_{1,j}$", "$e_1$ [m]"),
        Panel(_followers_of("e2", distinct=True), "$e_{2,j}$ [rad]",
              "(b) angle errors $e_{2,j}$", "$e_2$ [rad]"),
    ]  # fmt: skip
    return _two_panels(ds, panels, ax, "formation_errors", "Fig. 4 formation errors", options)


def wheel_torque_name(ds: xr.Dataset) -> str:
    """What reached the wheels (`tau_applied`) where the run recorded it, else the command: the
    variable the torque metrics read too (analysis/_metrics.py; io and analysis are siblings)."""
    return "tau_applied" if "tau_applied" in ds.data_vars else "tau"


def _wheel_torques(wheel: str) -> Draw:
    """The torque that reached the wheels, one line per follower; under actuators the command
    as a thin dotted line of the same colour, and a torque limit +-tau_max dashed."""

    def draw(ax: Axes, ds: xr.Dataset, linestyle: LineStyleType | None, label: bool) -> None:
        applied = wheel_torque_name(ds)
        _plot_followers(ax, ds, applied, linestyle=linestyle, label=label, wheel=wheel)
        if applied == "tau":
            return
        t = ds["time"].values
        for r in _robots(ds):
            ax.plot(t, ds["tau"].sel(robot=r.id, wheel=wheel).values, color=r.color, lw=0.6,
                    linestyle=":", alpha=0.7)  # fmt: skip
        limits = ds["torque_limit"].values if "torque_limit" in ds else np.array([])
        for k, limit in enumerate(np.unique(limits[np.isfinite(limits)])):
            for sign in (1.0, -1.0):
                first = label and k == 0 and sign > 0
                ax.axhline(sign * limit, color="0.2", linestyle="--", lw=0.9,
                           label="torque limit" if first else None)  # fmt: skip

    return draw


def torques(ds: xr.Dataset, ax: AxesArg = None, *, options: FigureOptions | None = None) -> Figure:
    """Paper Fig. 5 ("Control torque tau_j"): (a) tau_1 (right wheel), (b) tau_2 (left wheel).

    Under actuators (a torque limit, a motor lag) the lines are the torques that reached the
    wheels, the commands are thin dotted lines and the limit is dashed. `options`: the look of
    a new figure (``ax=None``; default: screen)."""
    at = ", at the wheels" if wheel_torque_name(ds) == "tau_applied" else ""
    panels = [
        Panel(_wheel_torques("right"), r"$\tau_{1,j}$ [N m]",
              rf"(a) $\tau_1$ (right wheel{at})", r"$\tau_1$ (right) [N m]"),
        Panel(_wheel_torques("left"), r"$\tau_{2,j}$ [N m]",
              rf"(b) $\tau_2$ (left wheel{at})", r"$\tau_2$ (left) [N m]"),
    ]  # fmt: skip
    return _two_panels(ds, panels, ax, "torques", "Fig. 5 control torques", options)


def _attack_bound(ds: xr.Dataset, var: str, robot: int) -> float:
    """max_t |var| for one robot (NaN if it has no finite sample): the true attack bound."""
    a = np.abs(ds[var].sel(robot=robot).values)
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else math.nan


def _estimates_with_bounds(est: str, attack: str) -> Draw:
    """One follower line of an attack-bound estimate each, and the true bound max_t |attack|
    as a dotted horizontal line in the follower's colour."""

    def draw(ax: Axes, ds: xr.Dataset, linestyle: LineStyleType | None, label: bool) -> None:
        _plot_followers(ax, ds, est, linestyle=linestyle, label=label)
        for r in _robots(ds):
            bound = _attack_bound(ds, attack, r.id)
            if np.isfinite(bound):
                ax.axhline(bound, color=r.color, linestyle=":", lw=1.2)

    return draw


def attack_estimates(
    ds: xr.Dataset, ax: AxesArg = None, *, options: FigureOptions | None = None
) -> Figure:
    """Paper Fig. 6 ("Estimates of attack signals"): a_hat_v and a_hat_w per follower.

    Each follower's true bound max_t |attack| is drawn as a dotted horizontal line in the
    follower's colour, for reference (the estimates should settle near/above it).
    `options`: the look of a new figure (``ax=None``; default: screen).
    """
    panels = [
        Panel(_estimates_with_bounds("a_hat_v", "attack_v"), r"$\hat a_{v,j}$ [m/s]",
              "(a) velocity attack-bound estimates", r"$\hat a_v$ [m/s]"),
        Panel(_estimates_with_bounds("a_hat_w", "attack_w"), r"$\hat a_{\omega,j}$ [rad/s]",
              "(b) angular attack-bound estimates", r"$\hat a_\omega$ [rad/s]"),
    ]  # fmt: skip
    proxies = [
        _style_proxy("estimate $\\hat a_j$ (solid)"),
        _style_proxy("true bound $\\max_t |a|$ (dotted)", ":"),
    ]
    return _two_panels(ds, panels, ax, "attack_estimates", "Fig. 6 attack estimates", options,
                       proxies, ncol=3)  # fmt: skip


def _rbf_of(r: Robot) -> Draw:
    def draw(ax: Axes, ds: xr.Dataset, linestyle: LineStyleType | None, label: bool) -> None:
        t = ds["time"].values
        out = ds["rbf_out"].sel(robot=r.id)
        ax.plot(t, out.sel(channel="linear").values, color=r.color, lw=1.2, label=r.label)
        ax.plot(t, out.sel(channel="angular").values, color=r.color, lw=1.2, linestyle="--")

    return draw


def rbf_outputs(
    ds: xr.Dataset, ax: AxesArg = None, *, options: FigureOptions | None = None
) -> Figure:
    """Paper Fig. 7 ("Outputs of RBFNs"): one panel per follower (on one Axes: every follower,
    by colour).

    Solid: W_1^T Phi (channel "linear"); dashed: W_2^T Phi (channel "angular"). `options`: the
    look of a new figure (``ax=None``; default: screen; paper: both columns wide).
    """
    followers = _robots(ds)
    panels = [Panel(_rbf_of(r), "RBFN output [N m]", r.label, "RBFN output [N m]")
              for r in followers]  # fmt: skip
    proxies = [
        _style_proxy(r"$\hat W_{1,j}^T \Phi_j$ (solid)"),
        _style_proxy(r"$\hat W_{2,j}^T \Phi_j$ (dashed)", "--"),
    ]
    if isinstance(ax, Axes):  # every follower on one Axes: colours tell them apart
        for p in panels:
            p.draw(ax, ds, None, True)
        _label_axes(ax, ds, "RBFN output [N m]")
        ax.legend(handles=[*ax.get_legend_handles_labels()[0], *proxies], fontsize="small")
        return _figure_of(ax)
    opts = options or SCREEN
    ncols = 2 if len(followers) > 1 else 1
    nrows = max(1, math.ceil(len(followers) / ncols))
    size = _size(opts, (9.0, 2.4 * nrows + 1.6), (PAGE_WIDTH, 1.7 * nrows + 0.9))
    with _new_style(options, ax):
        return _draw(ds, panels, ax, "rbf_outputs", "Fig. 7 RBFN outputs", (nrows, ncols),
                     size, opts, proxies, ncol=3)  # fmt: skip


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


def _two_channels(v: str, w: str, w_label: str) -> Draw:
    """The v channel (solid) on the panel's axes and the omega channel (dashed) on a twin axes
    on the right: m/s and rad/s each get their own scale and unit label."""

    def draw(ax: Axes, ds: xr.Dataset, linestyle: LineStyleType | None, label: bool) -> None:
        _plot_followers(ax, ds, v, linestyle="-", label=label)
        twin = ax.twinx()
        _plot_followers(twin, ds, w, linestyle="--", label=False)
        twin.set_ylabel(w_label)

    return draw


def impulse_attacks(
    ds: xr.Dataset,
    ax: Sequence[Axes] | np.ndarray | None = None,
    *,
    options: FigureOptions | None = None,
) -> Figure:
    """Paper Fig. 8 ("Simulation results for impulse attack signals"): a 3x2 grid.

    e1, e2 (each follower with its own line style and markers) / tau right, tau left / attack
    estimates and the applied attacks: the v channel (solid, in m/s, left axis) and the omega
    channel (dashed, in rad/s, on a twin axis on the right). Pulse onsets are marked by thin
    vertical lines in every panel. Six panels of five units: `ax` is None or six Axes (panels
    (e) and (f) add their twin axes to the given ones). `options`: the look of a new figure
    (``ax=None``; default: screen; paper: both columns wide).
    """
    if isinstance(ax, Axes):
        raise PlotError("impulse_attacks: six panels of five units do not overlay on one Axes; "
                        "pass six Axes (or none)")  # fmt: skip
    panels = [
        Panel(_followers_of("e1", distinct=True), "$e_{1,j}$ [m]", "(a) distance errors", ""),
        Panel(_followers_of("e2", distinct=True), "$e_{2,j}$ [rad]", "(b) angle errors", ""),
        Panel(_wheel_torques("right"), r"$\tau_{1,j}$ [N m]",
              "(c) right-wheel torque", ""),
        Panel(_wheel_torques("left"), r"$\tau_{2,j}$ [N m]",
              "(d) left-wheel torque", ""),
        Panel(_two_channels("a_hat_v", "a_hat_w", r"$\hat a_\omega$ [rad/s] (dashed)"),
              r"$\hat a_v$ [m/s] (solid)", "(e) attack-bound estimates", ""),
        Panel(_two_channels("attack_v", "attack_w", r"$a_\omega$ [rad/s] (dashed)"),
              r"$a_v$ [m/s] (solid)", "(f) applied attack signals", ""),
    ]  # fmt: skip
    proxies = [
        _style_proxy("v channel (solid, left axis)"),
        _style_proxy(r"$\omega$ channel (dashed, right axis)", "--"),
    ]
    opts = options or SCREEN
    with _new_style(options, ax):
        if ax is None:
            fig, grid = _new_figure(3, 2, _size(opts, (11.0, 9.0), (PAGE_WIDTH, 6.4)))
            axes = list(grid.ravel())
        else:
            axes, _ = _target_axes(ax, len(panels), "impulse_attacks")
        for k, (a, p) in enumerate(zip(axes, panels, strict=True)):
            p.draw(a, ds, None, True)
            _label_axes(a, ds, p.ylabel, p.caption, xlabel=ax is not None or k >= 4)
        _mark_pulses(axes, ds)
        if ax is None:
            return _finish(fig, ds, "Fig. 8 impulse attacks", opts, proxies)
    axes[0].legend(handles=[*axes[0].get_legend_handles_labels()[0], *proxies], fontsize="small")
    return _figure_of(axes[0])


def _mark_pulses(axes: Sequence[Axes], ds: xr.Dataset) -> None:
    """A thin vertical line at every attack pulse onset, in every panel (labelled once)."""
    for a in axes:
        for k, tp in enumerate(_pulse_times(ds)):
            a.axvline(
                tp,
                color="0.5",
                lw=0.8,
                linestyle="-.",
                zorder=0,
                label="attack pulse onset" if k == 0 else None,
            )


class FigureFunction(Protocol):
    def __call__(self, ds: xr.Dataset, *, options: FigureOptions | None = None) -> Figure: ...


FIGURES: dict[str, FigureFunction] = {
    "fig3_trajectories": trajectories,
    "fig4_formation_errors": formation_errors,
    "fig5_torques": torques,
    "fig6_attack_estimates": attack_estimates,
    "fig7_rbf_outputs": rbf_outputs,
}
IMPULSE_FIGURE: tuple[str, FigureFunction] = ("fig8_impulse", impulse_attacks)


def write_figures(
    ds: xr.Dataset,
    out_dir: str | pathlib.Path,
    impulse_panels: bool = False,
    *,
    options: FigureOptions | None = None,
) -> list[pathlib.Path]:
    """Write Figs. 3-7 (and Fig. 8 when `impulse_panels`) into `out_dir`, as `options` say
    (default ``FigureOptions()``: PNG at 120 dpi in the paper style).

    Creates `out_dir`; returns the written paths (``fig3_trajectories.png`` ...) in figure
    order. Each figure is released right after saving (they never enter a pyplot registry).
    """
    opts = options or FigureOptions()
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = list(FIGURES.items()) + ([IMPULSE_FIGURE] if impulse_panels else [])
    paths = []
    with style_context(opts):  # around the saving too: the PDF/SVG font types are read then
        for name, make in jobs:
            fig = make(ds, options=opts)
            path = out / f"{name}.{opts.format}"
            save_figure(fig, path, opts)
            fig.clear()
            paths.append(path)
    return paths
