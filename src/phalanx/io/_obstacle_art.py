"""Obstacles and contacts drawn in the plane (the trajectory figure, the animation): the
obstacles from the scenario a result carries (at rest: a moving one is drawn where it is
placed, dashed), the contacts from its clearances (docs/safety.md)."""

from __future__ import annotations

import tomllib

import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.patches import Circle, Polygon


def obstacles_of(ds: xr.Dataset) -> list[dict]:
    """The [[obstacles]] tables of the result's scenario ([] if none or unreadable)."""
    try:
        return list(tomllib.loads(ds.attrs.get("scenario", "")).get("obstacles", []))
    except tomllib.TOMLDecodeError:
        return []


def draw_obstacles(ax: Axes, ds: xr.Dataset, label: bool = True) -> None:
    """Every obstacle as a grey patch (a wall as a thick line)."""
    for k, spec in enumerate(obstacles_of(ds)):
        style = {"fc": "0.75", "ec": "0.35", "lw": 0.8, "zorder": 1,
                 "ls": "--" if spec.get("motion") else "-",
                 "label": "obstacles" if (label and k == 0) else None}  # fmt: skip
        if spec.get("kind") == "circle":
            ax.add_patch(Circle(tuple(spec["center"]), spec["radius"], **style))
        elif spec.get("kind") == "polygon":
            ax.add_patch(Polygon(np.asarray(spec["points"]), closed=True, **style))
        elif spec.get("kind") == "wall":
            p = np.asarray(spec["points"])
            ax.plot(p[:, 0], p[:, 1], color="0.35", lw=2.5, ls=style["ls"], zorder=1,
                    label=style["label"])  # fmt: skip


def draw_contacts(ax: Axes, ds: xr.Dataset) -> None:
    """A red cross where each robot's contact began (its clearance falling below 0)."""
    if "clearance_robots" not in ds.data_vars:
        return
    gap = ds.clearance_robots.transpose("time", "robot").values
    if "clearance_obstacles" in ds.data_vars:
        gap = np.fmin(gap, ds.clearance_obstacles.transpose("time", "robot").values)
    touching = np.nan_to_num(gap, nan=np.inf) < 0.0
    began = touching & ~np.vstack([np.zeros((1, gap.shape[1]), bool), touching[:-1]])
    k, j = np.nonzero(began)
    if not k.size:
        return
    x = ds.x.transpose("time", "robot").values[k, j]
    y = ds.y.transpose("time", "robot").values[k, j]
    ax.plot(x, y, "x", color="red", ms=7, mew=1.6, zorder=4, label=f"contacts ({k.size})")
