"""The figures of a run and of a comparison: the formation plane with a time slider, and the
time-series panels on one shared, linked time axis. A comparison is the same figures with one
group of traces per controller (colour = controller), a run one group (colour = robot).

Every trace carries `meta = {"panel", "group", "robot", "signal"}`, so the page (and its tests)
can tell which panel a trace belongs to without relying on trace order.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from typing import NamedTuple

import numpy as np
import xarray as xr

from ..io._obstacle_art import obstacles_of
from ..io._results import attacked_links
from ._page import decimate, typed

ROBOT_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
                 "#17becf", "#bcbd22", "#7f7f7f")  # fmt: skip
LEADER_COLOUR = "#222222"
ATTACKED = "#e53935"
LINK = "#9e9e9e"
MAX_FRAMES = 200  # slider steps; positions at each are the stored samples, not interpolated
TRAIL = 5.0  # [s] of path drawn behind each robot
# `failure` reads "[robot N: ]<quantity> — <reason> at t = <time> s" (docs/results.md)
FAILURE_RE = re.compile(
    r"^(?:robot (?P<robot>\d+): )?(?P<what>.*?)(?: at t = (?P<t>[-+0-9.eE]+) s)?$"
)


@dataclass(frozen=True)
class Panel:
    """A time-series panel: its title, unit and the signals it draws per follower
    (label, function of the Dataset and the follower id -> series over time)."""

    key: str
    title: str
    unit: str
    signals: tuple[tuple[str, str], ...]  # (label, kind:arg) see `_series`


PANELS = (
    Panel("e1", "distance error e1", "m", (("e1", "var:e1"),)),
    Panel("e2", "angle error e2", "rad", (("e2", "var:e2"),)),
    Panel("tau", "wheel torques tau (at the wheels under actuators)", "N m",
          (("tau right", "torque:tau:wheel:right"), ("tau left", "torque:tau:wheel:left"))),
    Panel("a_hat_v", "a_hat_v against the true bound max|a_v|", "m/s",
          (("a_hat_v", "var:a_hat_v"), ("max|a_v|", "bound:attack_v"))),
    Panel("a_hat_w", "a_hat_w against the true bound max|a_w|", "rad/s",
          (("a_hat_w", "var:a_hat_w"), ("max|a_w|", "bound:attack_w"))),
    Panel("rbf", "RBF network outputs", "N m", (("W1^T Phi", "sel:rbf_out:channel:linear"),
                                                ("W2^T Phi", "sel:rbf_out:channel:angular"))),
    Panel("v", "leader v: received vs transmitted", "m/s",
          (("received v", "var:received_v"), ("transmitted v", "leader:v"))),
    Panel("w", "leader omega: received vs transmitted", "rad/s",
          (("received omega", "var:received_w"), ("transmitted omega", "leader:omega"))),
)  # fmt: skip


def followers(ds: xr.Dataset) -> list[int]:
    return [int(r) for r, lead in zip(ds.robot.values, ds.leader.values, strict=True) if lead >= 0]


def _series(ds: xr.Dataset, robot: int, spec: str) -> np.ndarray:
    """The series `spec` names for `robot` (NaN where the run does not have it)."""
    kind, *args = spec.split(":")
    n = ds.sizes["time"]
    name = args[0]
    if name not in ds:
        return np.full(n, np.nan)
    if kind == "var":
        return ds[name].sel(robot=robot).values.astype(float)
    if kind == "torque":  # what reached the wheels where recorded (tau_applied), else tau
        name = "tau_applied" if "tau_applied" in ds else name
        return ds[name].sel({"robot": robot, args[1]: args[2]}).values.astype(float)
    if kind == "sel":
        return ds[name].sel({"robot": robot, args[1]: args[2]}).values.astype(float)
    if kind == "bound":  # the true attack bound: max |a| over the run, drawn as a level
        a = np.abs(ds[name].sel(robot=robot).values.astype(float))
        peak = float(np.nanmax(a)) if np.isfinite(a).any() else math.nan
        return np.full(n, peak)
    if kind == "leader":  # what the leader transmits: its own (true) state
        lead = int(ds.leader.sel(robot=robot))
        return ds[name].sel(robot=lead).values.astype(float)
    raise ValueError(spec)


def failure_of(ds: xr.Dataset) -> dict | None:
    """Where and why a failed run stopped: {"text", "robot", "time"} from `failure`; None for a
    run that completed."""
    if ds.attrs.get("status", "ok") == "ok":
        return None
    text = str(ds.attrs.get("failure", "")) or "the run stopped early (no reason recorded)"
    m = FAILURE_RE.match(text)
    robot = int(m["robot"]) if m and m["robot"] else None
    t = float(m["t"]) if m and m["t"] else float(ds.time.values[-1])
    return {"text": text, "robot": robot, "time": t}


def _colour(i: int) -> str:
    return ROBOT_COLOURS[i % len(ROBOT_COLOURS)]


def _axes(row: int) -> tuple[str, str]:
    return ("x", "y") if row == 1 else (f"x{row}", f"y{row}")


def timeseries_figure(groups: Sequence[tuple[str, xr.Dataset]], height_per_panel: int = 210):
    """Every panel stacked on one time axis (zooming one zooms all: `shared_xaxes`), one trace
    per group x follower x signal, decimated for display (min/max per bucket). A plain figure
    dict: plotly's validation of thousands of arrays would cost seconds and add nothing."""
    from plotly.subplots import make_subplots  # type: ignore[import-untyped]

    multi = len(groups) > 1
    grid = make_subplots(
        rows=len(PANELS), cols=1, shared_xaxes=True, vertical_spacing=0.025,
        subplot_titles=[f"{p.title} [{p.unit}]" for p in PANELS],
    )  # fmt: skip
    for row, panel in enumerate(PANELS, start=1):
        grid.update_yaxes(title_text=panel.unit, row=row, col=1)
    grid.update_xaxes(title_text="t [s]", row=len(PANELS), col=1)
    grid.update_layout(template="plotly_white")
    data = []
    dashes = ("solid", "dash")
    for g, (label, ds) in enumerate(groups):
        t = ds.time.values.astype(float)
        for j, robot in enumerate(followers(ds)):
            colour = _colour(g if multi else j)
            who = f"{label}, robot {robot}" if multi else f"robot {robot}"
            for row, panel in enumerate(PANELS, start=1):
                xa, ya = _axes(row)
                for s, (name, spec) in enumerate(panel.signals):
                    tx, y = decimate(t, _series(ds, robot, spec))
                    data.append({
                        "type": "scatter", "mode": "lines", "x": typed(tx), "y": typed(y),
                        "xaxis": xa, "yaxis": ya, "name": f"{who}: {name}",
                        "legendgroup": label if multi else f"robot {robot}",
                        "showlegend": row == 1 and s == 0,
                        "line": {"color": colour, "dash": dashes[s % 2], "width": 1.4},
                        "hovertemplate": f"{who}<br>t = %{{x:.3f}} s<br>{name} = %{{y:.5g}} "
                        f"{panel.unit}<extra></extra>",
                        "meta": {"panel": panel.key, "group": label, "robot": robot,
                                 "signal": name},
                    })  # fmt: skip
    t0 = float(groups[0][1].time.values[0])
    shapes = [_vline(t0, "#444", "dot")]  # the time cursor, moved by the formation slider
    for _, ds in groups:
        fail = failure_of(ds)
        if fail is not None:
            shapes.append(_vline(fail["time"], ATTACKED, "dash"))
    layout = grid.to_dict()["layout"]
    layout.update(
        height=height_per_panel * len(PANELS), hovermode="closest", shapes=shapes,
        margin={"l": 70, "r": 20, "t": 40, "b": 50},
        legend={"orientation": "h", "y": 1.0, "yanchor": "bottom", "x": 0},
    )  # fmt: skip
    return {"data": data, "layout": layout}


def _vline(t: float, colour: str, dash: str) -> dict:
    return {"type": "line", "xref": "x", "yref": "paper", "x0": t, "x1": t, "y0": 0, "y1": 1,
            "line": {"color": colour, "width": 1, "dash": dash}}  # fmt: skip


def frame_indices(t: np.ndarray, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Sample indices of the slider steps: evenly spaced stored samples, the last included."""
    n = len(t)
    if n <= max_frames:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, max_frames)).astype(int))


def _angle(theta: np.ndarray) -> list[float]:
    """Plotly's marker angle (degrees clockwise from up) of a heading (radians from +x)."""
    return [float(a) for a in 90.0 - np.degrees(theta)]


class _Plane(NamedTuple):
    """The arrays of one run the plane draws, read from the Dataset once."""

    t: np.ndarray
    x: np.ndarray  # (time, robot)
    y: np.ndarray
    theta: np.ndarray
    robots: list[int]
    leaders: list[int]  # index of each robot's leader, -1 for the root
    attacked: np.ndarray  # (time, robot): the follower's link is attacked (io.attacked_links)


def _plane(ds: xr.Dataset) -> _Plane:
    robots = [int(r) for r in ds.robot.values]
    where = {r: i for i, r in enumerate(robots)}
    leaders = [where.get(int(lead), -1) if lead >= 0 else -1 for lead in ds.leader.values]
    return _Plane(ds.time.values, ds.x.values, ds.y.values, ds.theta.values, robots, leaders,
                  attacked_links(ds))  # fmt: skip


def _index(ds: xr.Dataset, robot: int) -> int:
    return int(np.flatnonzero(ds.robot.values == robot)[0])


def _plane_traces(label: str, p: _Plane, k: int, g: int, multi: bool) -> list[dict]:
    """The moving traces of one group at sample `k`: robots, links (grey and red), trails."""
    t, x, y, th, robots = p.t, p.x, p.y, p.theta, p.robots
    colours = [
        _colour(g) if multi else (LEADER_COLOUR if li < 0 else _colour(i - 1))
        for i, li in enumerate(p.leaders)
    ]
    links: dict[bool, tuple[list, list]] = {False: ([], []), True: ([], [])}
    for i, li in enumerate(p.leaders):
        if li < 0:
            continue
        xs, ys = links[bool(p.attacked[k, i])]
        xs += [_r(x[k, li]), _r(x[k, i]), None]
        ys += [_r(y[k, li]), _r(y[k, i]), None]
    start = int(np.searchsorted(t, t[k] - TRAIL))
    step = max(1, (k - start) // 20)
    tx: list = []
    ty: list = []
    for i in range(len(robots)):
        tx += [*_mm(x[start : k + 1 : step, i]), _r(x[k, i]), None]
        ty += [*_mm(y[start : k + 1 : step, i]), _r(y[k, i]), None]
    prefix = f"{label}: " if multi else ""
    hover = [
        f"{prefix}robot {r}<br>x = {x[k, i]:.4f} m<br>y = {y[k, i]:.4f} m<br>"
        f"theta = {th[k, i]:.4f} rad<br>t = {t[k]:.3f} s"
        for i, r in enumerate(robots)
    ]
    return [
        {"type": "scatter", "x": links[False][0], "y": links[False][1], "mode": "lines",
         "line": {"color": LINK, "width": 1.5}, "hoverinfo": "skip",
         "name": f"{prefix}links", "meta": {"role": "links", "group": label}},
        {"type": "scatter", "x": links[True][0], "y": links[True][1], "mode": "lines",
         "line": {"color": ATTACKED, "width": 2.5}, "hoverinfo": "skip",
         "name": f"{prefix}links under attack", "meta": {"role": "attacked", "group": label}},
        {"type": "scatter", "x": tx, "y": ty, "mode": "lines", "hoverinfo": "skip",
         "line": {"color": _colour(g) if multi else "#5c6bc0", "width": 1.6},
         "opacity": 0.6, "name": f"{prefix}trails ({TRAIL:g} s)",
         "meta": {"role": "trails", "group": label}},
        {"type": "scatter", "x": [float(v) for v in x[k]], "y": [float(v) for v in y[k]],
         "mode": "markers", "name": f"{prefix}robots",
         "marker": {"symbol": "triangle-up", "size": 15, "angle": _angle(th[k]),
                    "color": colours, "line": {"color": "white", "width": 1}},
         "text": hover, "hovertemplate": "%{text}<extra></extra>",
         "meta": {"role": "robots", "group": label, "robots": robots}},
    ]  # fmt: skip


def formation_figure(groups: Sequence[tuple[str, xr.Dataset]]) -> dict:
    """The plane: every robot's whole path (faint), and, at the slider's time, the robots as
    markers pointing along their heading, leader-follower links (red while the follower's
    received data is attacked) and the last TRAIL seconds of path. The slider's steps are
    stored samples; the frames carry the exact stored positions of the robots."""
    multi = len(groups) > 1
    data: list[dict] = []
    t = groups[0][1].time.values.astype(float)
    ks = frame_indices(t)
    planes = [_plane(ds) for _, ds in groups]
    for g, (label, ds) in enumerate(groups):
        # a path is smooth: a stride keeps x and y paired (min/max buckets would not)
        stride = max(1, ds.sizes["time"] // 1000)
        xs: list = []
        ys: list = []
        for i in range(ds.sizes["robot"]):
            xs += [*_mm(ds.x.values[::stride, i]), _r(ds.x.values[-1, i]), None]
            ys += [*_mm(ds.y.values[::stride, i]), _r(ds.y.values[-1, i]), None]
        data.append({
            "type": "scatter", "x": xs, "y": ys, "mode": "lines", "hoverinfo": "skip",
            "opacity": 0.25, "line": {"color": _colour(g) if multi else "#607d8b", "width": 1},
            "name": f"{label}: paths" if multi else "paths",
            "meta": {"role": "paths", "group": label},
        })  # fmt: skip
    n_static = len(data)
    # a failed run opens where it failed; anything else at its start
    first = len(ks) - 1 if not multi and failure_of(groups[0][1]) is not None else 0
    for g, (label, ds) in enumerate(groups):
        data += _plane_traces(label, planes[g], _at(ds, t[ks[first]]), g, multi)
    for label, ds in groups:
        fail = failure_of(ds)
        if fail is None:
            continue
        k = ds.sizes["time"] - 1
        who = [fail["robot"]] if fail["robot"] is not None else list(followers(ds))
        idx = [_index(ds, r) for r in who if r in ds.robot.values]
        data.append({
            "type": "scatter", "mode": "markers",
            "x": [float(ds.x.values[k, i]) for i in idx],
            "y": [float(ds.y.values[k, i]) for i in idx],
            "marker": {"symbol": "x", "size": 16, "color": ATTACKED},
            "name": f"{label}: failed here" if multi else "failed here",
            "hovertemplate": f"{fail['text']}<extra></extra>",
            "meta": {"role": "failure", "group": label},
        })  # fmt: skip
    moving = list(range(n_static, n_static + 4 * len(groups)))
    frames = []
    steps = []
    for k in ks:
        tk = float(t[k])
        name = f"{tk:.6g}"
        fdata: list[dict] = []
        for g, (label, ds) in enumerate(groups):
            traces = _plane_traces(label, planes[g], _at(ds, tk), g, multi)
            fdata += [_moving(tr) for tr in traces]
        frames.append({"name": name, "data": fdata, "traces": moving})
        steps.append({
            "label": f"{tk:.2f}", "value": name, "method": "animate",
            "args": [[name], {"mode": "immediate", "frame": {"duration": 0, "redraw": False},
                              "transition": {"duration": 0}}],
        })  # fmt: skip
    layout = {
        "height": 640, "hovermode": "closest", "template": _template(),
        "xaxis": {"title": {"text": "x [m]"}},
        "yaxis": {"title": {"text": "y [m]"}, "scaleanchor": "x"},
        "margin": {"l": 70, "r": 20, "t": 30, "b": 40},
        "sliders": [{"active": first, "steps": steps, "x": 0.08, "len": 0.92, "y": -0.02,
                     "yanchor": "top", "pad": {"t": 40},
                     "currentvalue": {"prefix": "t = ", "suffix": " s"}}],
        "updatemenus": [{"type": "buttons", "showactive": False, "x": 0.0, "y": -0.02,
                         "xanchor": "left", "yanchor": "top", "pad": {"t": 40}, "buttons": [
            {"label": "▶", "method": "animate",
             "args": [None, {"frame": {"duration": 60, "redraw": False}, "fromcurrent": True,
                             "transition": {"duration": 0}}]},
            {"label": "❚❚", "method": "animate",
             "args": [[None], {"mode": "immediate", "frame": {"duration": 0, "redraw": False},
                               "transition": {"duration": 0}}]},
        ]}],
    }  # fmt: skip
    shapes = obstacle_shapes(groups[0][1])
    if shapes:
        layout["shapes"] = shapes
    return {"data": data, "layout": layout, "frames": frames}


def obstacle_shapes(ds: xr.Dataset) -> list[dict]:
    """The scenario's obstacles as plotly layout shapes (at rest; a moving one dashed)."""
    out = []
    for spec in obstacles_of(ds):
        line = {"color": "#616161", "width": 1, "dash": "dash" if spec.get("motion") else "solid"}
        base = {"xref": "x", "yref": "y", "line": line, "layer": "below"}
        if spec.get("kind") == "circle":
            (cx, cy), r = spec["center"], spec["radius"]
            out.append({**base, "type": "circle", "x0": cx - r, "y0": cy - r, "x1": cx + r,
                        "y1": cy + r, "fillcolor": "rgba(158,158,158,0.5)"})  # fmt: skip
        elif spec.get("kind") in ("polygon", "wall"):
            pts = spec["points"]
            path = "M " + " L ".join(f"{x:.6g},{y:.6g}" for x, y in pts)
            if spec["kind"] == "polygon":
                out.append({**base, "type": "path", "path": path + " Z",
                            "fillcolor": "rgba(158,158,158,0.5)"})  # fmt: skip
            else:
                out.append({**base, "type": "path", "path": path,
                            "line": {**line, "width": 4}})  # fmt: skip
    return out


def _moving(trace: dict) -> dict:
    """What a frame changes in a trace: its points (and the markers' headings and hover text);
    plotly merges it into the trace, so styles need not repeat in every frame."""
    out = {k: trace[k] for k in ("x", "y", "text") if k in trace}
    if "marker" in trace:
        out["marker"] = {"angle": trace["marker"]["angle"]}
    return out


@cache
def _template() -> dict:
    """plotly's white theme as a plain dict (once per process)."""
    import plotly.io as pio  # type: ignore[import-untyped]

    return pio.templates["plotly_white"].to_plotly_json()


def _r(v) -> float | None:
    """A display coordinate to the millimetre (a path or trail, not a marker)."""
    v = float(v)
    return round(v, 3) if math.isfinite(v) else None


def _mm(values: np.ndarray) -> list:
    return [_r(v) for v in values]


def _at(ds: xr.Dataset, t: float) -> int:
    """The last stored sample of `ds` at or before `t` (a run of a comparison that failed early
    stays where it stopped)."""
    times = ds.time.values
    k = int(np.searchsorted(times, t + 1e-9, side="right")) - 1
    return min(max(k, 0), len(times) - 1)
