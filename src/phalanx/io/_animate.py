"""Animation of a result (`phalanx animate`): robots as oriented triangles, the followers'
sensor points (d_j ahead of the axle, eq. 1), the leader-follower links from the leader to the
follower's sensor (red dashed while that link's attack of eq. 5 is nonzero), and trails.

Reads a result Dataset, never simulates. GIF through matplotlib's PillowWriter (Pillow is a
dependency); MP4 through FFMpegWriter only if ffmpeg is installed.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
import xarray as xr
from matplotlib import animation
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from .._errors import AnimationError

ATTACK_VARS = ("attack_theta", "attack_v", "attack_w")


def triangle(x: float, y: float, theta: float, size: float) -> np.ndarray:
    """Vertices of an isosceles triangle at (x, y) pointing along theta."""
    pts = np.array([[1.0, 0.0], [-0.6, 0.55], [-0.6, -0.55]]) * size
    c, s = np.cos(theta), np.sin(theta)
    return pts @ np.array([[c, s], [-s, c]]) + np.array([x, y])


def frame_indices(n_samples: int, every: int) -> np.ndarray:
    """The sample indices drawn: 0, every, 2 every, ... (< n_samples)."""
    return np.arange(0, n_samples, every)


def attacked(ds: xr.Dataset) -> np.ndarray:
    """(time, robot) bool: the follower's incoming link carries a nonzero attack."""
    flags = np.zeros((ds.sizes["time"], ds.sizes["robot"]), dtype=bool)
    for v in ATTACK_VARS:
        if v in ds:
            a = ds[v].transpose("time", "robot").values
            flags |= np.nan_to_num(np.abs(a)) > 0
    return flags


class Animation(NamedTuple):
    path: Path
    frames: int


def write_animation(
    ds: xr.Dataset,
    out: str | Path,
    fps: int = 20,
    every: int = 10,
    trail: float = 10.0,
    dpi: int = 80,
) -> Animation:
    """Animate a result into `out` (.gif through Pillow, or .mp4 with ffmpeg): robots as
    oriented triangles, the followers' sensor points, the leader-follower links (red dashed
    while attacked) and `trail` seconds of trails; every `every`-th sample is a frame, shown
    at `fps` frames per second. Raises AnimationError for an unknown format, a missing
    encoder or an empty result."""
    out = Path(out)
    suffix = out.suffix.lower()
    writer: animation.AbstractMovieWriter
    if suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    elif suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise AnimationError(
                f"{out}: writing .mp4 needs ffmpeg, which is not installed; use a .gif name"
            )
        writer = animation.FFMpegWriter(fps=fps)
    else:
        raise AnimationError(f"{out}: unknown animation format {suffix!r} (use .gif or .mp4)")
    if ds.sizes["time"] == 0:
        raise AnimationError("the result has no samples")
    out.parent.mkdir(parents=True, exist_ok=True)

    t = ds.time.values
    rid = [int(r) for r in ds.robot.values]
    leader = [int(v) for v in ds.leader.values]
    col = {r: k for k, r in enumerate(rid)}
    x, y, th = (ds[v].transpose("time", "robot").values for v in ("x", "y", "theta"))
    d = np.nan_to_num(ds.sensor_offset.values)
    sx, sy = x + d * np.cos(th), y + d * np.sin(th)
    hit = attacked(ds)
    fin = np.isfinite(x) & np.isfinite(y)
    xmin, xmax = np.nanmin(x[fin]), np.nanmax(x[fin])
    ymin, ymax = np.nanmin(y[fin]), np.nanmax(y[fin])
    extent = max(xmax - xmin, ymax - ymin, 1.0)
    pad = 0.08 * extent
    size = 0.03 * extent
    colors = [f"C{k % 10}" for k in range(len(rid))]

    fig = Figure(figsize=(6.4, 6.0), layout="constrained")
    ax = fig.subplots()
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - pad, ymax + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{ds.attrs.get('scenario_name', '')}  (red dashed: link under attack)")
    trails = [ax.plot([], [], color=colors[k], lw=1.0, alpha=0.6)[0] for k in range(len(rid))]
    bodies = []
    for k in range(len(rid)):
        patch = Polygon(triangle(0, 0, 0, size), closed=True, fc=colors[k], ec="k", lw=0.6)
        ax.add_patch(patch)
        bodies.append(patch)
    fol = [k for k in range(len(rid)) if leader[k] >= 0]
    links = {k: ax.plot([], [], color="0.4", lw=1.0)[0] for k in fol}
    sensors = ax.plot([], [], "k.", ms=4, label="sensor points")[0]
    label = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize="small")
    ax.legend(
        handles=[
            Polygon(triangle(0, 0, 0, 1), fc=colors[k], ec="k", label=f"robot {rid[k]}")
            for k in range(len(rid))
        ],
        fontsize="x-small",
        loc="lower right",
    )

    frames = frame_indices(len(t), every)
    with writer.saving(fig, str(out), dpi=dpi):
        for i in frames:
            lo = np.searchsorted(t, t[i] - trail)
            for k in range(len(rid)):
                trails[k].set_data(x[lo : i + 1, k], y[lo : i + 1, k])
                if np.isfinite([x[i, k], y[i, k], th[i, k]]).all():
                    bodies[k].set_xy(triangle(x[i, k], y[i, k], th[i, k], size))
                    bodies[k].set_visible(True)
                else:
                    bodies[k].set_visible(False)
            for k in fol:
                j = col[leader[k]]
                links[k].set_data([x[i, j], sx[i, k]], [y[i, j], sy[i, k]])
                links[k].set_color("red" if hit[i, k] else "0.4")
                links[k].set_linestyle("--" if hit[i, k] else "-")
            sensors.set_data(sx[i, fol], sy[i, fol])
            label.set_text(f"t = {t[i]:6.2f} s")
            writer.grab_frame()
    fig.clear()
    return Animation(out, len(frames))
