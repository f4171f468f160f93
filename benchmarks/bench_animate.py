"""Speed of `phalanx animate` against the way it used to draw, as a ratio measured in one process
on the same result and the same settings (fps, every, trail, dpi).

    python benchmarks/bench_animate.py [--result runs/paper-sine/result.nc] [--seconds 80]
                                       [--every 10] [--fps 20] [--trail 10]

The reference redraws the whole figure for every frame (matplotlib's PillowWriter: `grab_frame`
saves the figure, so axes, ticks, grid, legend and the constrained layout are drawn again each
time); `phalanx.animate` draws the static background once and redraws only the moving artists,
then hands the pixels to Pillow. Without --result the 80 s paper-sine run is simulated first
(~30 s). --seconds cuts the result to its first seconds (the reference takes minutes on the
whole run). Wall and CPU times are both printed: the machine is shared and the CPU ratio is the
steadier one. Run on demand (not part of the tests).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import xarray as xr
from matplotlib import animation
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

import phalanx as px
from phalanx.io._animate import attacked, frame_indices, poses, triangle


def reference_animation(
    ds: xr.Dataset, out: Path, fps: int, every: int, trail: float, dpi: int
) -> int:
    """The animation as it was drawn before: the same artists and frames, with the whole
    figure drawn again by the movie writer for each frame."""
    p = poses(ds)
    ids = [int(r) for r in ds.robot.values]
    leader = [int(v) for v in ds.leader.values]
    col = {r: k for k, r in enumerate(ids)}
    hit = attacked(ds)
    fin = np.isfinite(p.x) & np.isfinite(p.y)
    xmin, xmax, ymin, ymax = p.x[fin].min(), p.x[fin].max(), p.y[fin].min(), p.y[fin].max()
    extent = max(xmax - xmin, ymax - ymin, 1.0)
    pad, size = 0.08 * extent, 0.03 * extent
    colors = [f"C{k % 10}" for k in range(len(ids))]
    fig = Figure(figsize=(6.4, 6.0), layout="constrained")
    ax = fig.subplots()
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - pad, ymax + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{ds.attrs.get('scenario_name', '')}  (red dashed: link under attack)")
    trails = [ax.plot([], [], color=c, lw=1.0, alpha=0.6)[0] for c in colors]
    bodies = [Polygon(triangle(0, 0, 0, size), fc=c, ec="k", lw=0.6) for c in colors]
    for b in bodies:
        ax.add_patch(b)
    fol = [k for k in range(len(ids)) if leader[k] >= 0]
    links = {k: ax.plot([], [], color="0.4", lw=1.0)[0] for k in fol}
    sensors = ax.plot([], [], "k.", ms=4)[0]
    clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize="small")
    handles = [Polygon(triangle(0, 0, 0, 1), fc=c, ec="k", label=f"robot {r}")
               for r, c in zip(ids, colors, strict=True)]  # fmt: skip
    ax.legend(handles=handles, fontsize="x-small", loc="lower right")

    frames = frame_indices(len(p.t), every)
    writer = animation.PillowWriter(fps=fps)
    with writer.saving(fig, str(out), dpi=dpi):
        for i in frames:
            lo = np.searchsorted(p.t, p.t[i] - trail)
            for k in range(len(ids)):
                trails[k].set_data(p.x[lo : i + 1, k], p.y[lo : i + 1, k])
                shown = bool(np.isfinite([p.x[i, k], p.y[i, k], p.theta[i, k]]).all())
                bodies[k].set_visible(shown)
                if shown:
                    bodies[k].set_xy(triangle(p.x[i, k], p.y[i, k], p.theta[i, k], size))
            for k in fol:
                j = col[leader[k]]
                links[k].set_data([p.x[i, j], p.sx[i, k]], [p.y[i, j], p.sy[i, k]])
                links[k].set_color("red" if hit[i, k] else "0.4")
                links[k].set_linestyle("--" if hit[i, k] else "-")
            sensors.set_data(p.sx[i, fol], p.sy[i, fol])
            clock.set_text(f"t = {p.t[i]:6.2f} s")
            writer.grab_frame()
    return len(frames)


def timed(fn: Callable[[], int]) -> tuple[int, float, float]:
    """(frames, wall s, CPU s) of one call."""
    wall, cpu = time.perf_counter(), time.process_time()
    frames = fn()
    return frames, time.perf_counter() - wall, time.process_time() - cpu


def load(result: Path | None, seconds: float) -> xr.Dataset:
    if result is None:
        ds = px.simulate(px.load_scenario("paper-sine"), progress=True)
    else:
        ds = px.open_result(result)
    return ds.sel(time=slice(None, seconds)).load()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--result", type=Path, help="a result.nc (default: simulate paper-sine)")
    p.add_argument("--seconds", type=float, default=80.0, help="animate the first seconds")
    p.add_argument("--every", type=int, default=10)
    p.add_argument("--fps", type=int, default=20)
    p.add_argument("--trail", type=float, default=10.0)
    p.add_argument("--dpi", type=int, default=80)
    args = p.parse_args()
    ds = load(args.result, args.seconds)
    settings = {"fps": args.fps, "every": args.every, "trail": args.trail, "dpi": args.dpi}
    with tempfile.TemporaryDirectory() as tmp:
        new = timed(lambda: px.animate(ds, Path(tmp) / "new.gif", **settings).frames)
        ref = timed(lambda: reference_animation(ds, Path(tmp) / "ref.gif", **settings))
    assert new[0] == ref[0], "the two animations must have the same frames"
    span = float(ds.time[-1] - ds.time[0])
    print(f"phalanx {px.__version__}: animate {span:g} s of {ds.attrs.get('scenario_name')}, "
          f"{new[0]} frames ({', '.join(f'{k}={v}' for k, v in settings.items())})")  # fmt: skip
    for name, (_, wall, cpu) in (("reference (full redraw)", ref), ("phalanx.animate", new)):
        print(f"  {name:24s} wall {wall:7.1f} s   cpu {cpu:7.1f} s   "
              f"{1e3 * cpu / new[0]:5.1f} ms cpu/frame")  # fmt: skip
    print(f"  speed-up: wall {ref[1] / new[1]:.1f}x, cpu {ref[2] / new[2]:.1f}x")


if __name__ == "__main__":
    main()
