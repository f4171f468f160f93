"""Animation of a result (`phalanx animate`): robots as oriented triangles labelled with their
ids, the followers' sensor points (d_j ahead of the axle, eq. 1), the leader-follower links from
the leader to the follower's sensor (red dashed while that link's attack of eq. 5 is nonzero),
and trails.

Reads a result Dataset, never simulates. The axes, grid, labels and legend are drawn once; each
frame restores that background and redraws only the artists that move (blitting on the Agg
canvas), whose pixels go straight to Pillow (GIF, one palette shared by every frame) or to an
ffmpeg pipe (MP4, only if ffmpeg is installed). The axis limits are fixed for the whole
animation and hold every finite pose of the run.
"""

from __future__ import annotations

import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import xarray as xr
from matplotlib import animation
from matplotlib.artist import Artist
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon
from matplotlib.transforms import ScaledTranslation
from PIL import Image

from .._errors import AnimationError
from .._progress import Progress, run_bar
from ._atomic import OutputError, atomic_file, atomic_path, reason
from ._obstacle_art import draw_obstacles
from ._results import attacked_links

MARGIN = 0.08  # of the larger extent, around every pose: room for bodies and id labels
BODY = 0.03  # body (triangle) length, of the larger extent
WIDTH = 6.4  # in, figure width; the height follows the aspect of the limits
PALETTE_SAMPLES = 8  # frames whose colours make the GIF's shared palette


def triangle(x: float, y: float, theta: float, size: float) -> np.ndarray:
    """Vertices of an isosceles triangle at (x, y) pointing along theta."""
    pts = np.array([[1.0, 0.0], [-0.6, 0.55], [-0.6, -0.55]]) * size
    c, s = np.cos(theta), np.sin(theta)
    return pts @ np.array([[c, s], [-s, c]]) + np.array([x, y])


def frame_indices(n_samples: int, every: int) -> np.ndarray:
    """The sample indices drawn: 0, every, 2 every, ... (< n_samples)."""
    return np.arange(0, n_samples, every)


class Animation(NamedTuple):
    path: Path
    frames: int


class Poses(NamedTuple):
    """(time, robot) arrays of a result: positions, headings, sensor points, attack flags."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    sx: np.ndarray
    sy: np.ndarray
    hit: np.ndarray


def poses(ds: xr.Dataset) -> Poses:
    x, y, th = (ds[v].transpose("time", "robot").values for v in ("x", "y", "theta"))
    d = np.nan_to_num(ds.sensor_offset.values)
    sensor_x, sensor_y = x + d * np.cos(th), y + d * np.sin(th)
    return Poses(ds.time.values, x, y, th, sensor_x, sensor_y, attacked_links(ds))


def frame_limits(p: Poses, margin: float = MARGIN) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) holding every finite robot position and sensor point of the
    run, at every sample, with `margin` x the larger extent around them (at least 1 m)."""
    xs = np.concatenate([p.x.ravel(), p.sx.ravel()])
    ys = np.concatenate([p.y.ravel(), p.sy.ravel()])
    fin = np.isfinite(xs) & np.isfinite(ys)
    if not fin.any():
        raise AnimationError("the result has no finite robot position to animate")
    xs, ys = xs[fin], ys[fin]
    pad = margin * max(np.ptp(xs), np.ptp(ys), 1.0)
    return xs.min() - pad, xs.max() + pad, ys.min() - pad, ys.max() + pad


class Scene:
    """The figure of an animation: a static background drawn once, and the artists that move,
    updated in place for each sample (`draw(i)` returns the frame's RGB pixels)."""

    def __init__(self, ds: xr.Dataset, p: Poses, trail: float, dpi: int, labels: bool) -> None:
        self.p, self.trail = p, trail
        self.ids = [int(r) for r in ds.robot.values]
        leader = [int(v) for v in ds.leader.values]
        col = {r: k for k, r in enumerate(self.ids)}
        self.links_of = [(k, col[leader[k]]) for k in range(len(self.ids)) if leader[k] >= 0]
        self.limits = frame_limits(p)
        xmin, xmax, ymin, ymax = self.limits
        extent = max(xmax - xmin, ymax - ymin)
        self.size = BODY * extent / (1 + 2 * MARGIN)
        # the axes box is ~0.8 in narrower than the figure (y label) and ~0.9 in shorter (title,
        # x label): size the figure so that the equal-aspect box fills it
        box_w = WIDTH - 0.8
        height = float(np.clip(box_w * (ymax - ymin) / (xmax - xmin) + 0.9, 3.2, 8.0))
        self.fig = Figure(figsize=(WIDTH, height), dpi=dpi, layout="constrained")
        self.canvas = FigureCanvasAgg(self.fig)
        self.ax = self.fig.subplots()
        self._background(ds)
        self._artists(labels)
        # lay out and draw everything that does not move, once
        self.canvas.draw()
        self.fig.set_layout_engine("none")  # the layout is fixed from here on
        self.bg = self.canvas.copy_from_bbox(self.fig.bbox)

    def _background(self, ds: xr.Dataset) -> None:
        ax = self.ax
        xmin, xmax, ymin, ymax = self.limits
        ax.set_xlim(xmin, xmax)
        ax.set_ylim(ymin, ymax)
        ax.set_aspect("equal", adjustable="box")  # keeps the limits, sizes the box
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{ds.attrs.get('scenario_name', '')}  (red dashed: link under attack)")
        colors = self.colors = [f"C{k % 10}" for k in range(len(self.ids))]
        handles = [
            Polygon(triangle(0, 0, 0, 1), fc=c, ec="k", label=f"robot {r}")
            for r, c in zip(self.ids, colors, strict=True)
        ]
        draw_obstacles(ax, ds, label=False)
        ax.legend(handles=handles, fontsize="x-small", loc="lower right")

    def _artists(self, labels: bool) -> None:
        """The moving artists, `animated` so that the background draw leaves them out."""
        ax = self.ax
        self.trails = [ax.plot([], [], color=c, lw=1.0, alpha=0.6)[0] for c in self.colors]
        self.bodies = [
            Polygon(triangle(0, 0, 0, self.size), closed=True, fc=c, ec="k", lw=0.6)
            for c in self.colors
        ]
        for body in self.bodies:
            ax.add_patch(body)
        self.links = {k: ax.plot([], [], color="0.4", lw=1.0)[0] for k, _ in self.links_of}
        self.sensors = ax.plot([], [], "k.", ms=4, label="sensor points")[0]
        self.clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize="small")
        # ids above and to the right of each robot, a fixed offset in points, clear of the body;
        # drawn as text-shaped markers: a marker's path is built once, a Text is laid out and
        # rasterised anew at every draw (it was 40 % of a frame)
        offset = ax.transData + ScaledTranslation(8 / 72, 7 / 72, self.fig.dpi_scale_trans)
        self.labels: list[Line2D] = (
            [ax.plot([], [], linestyle="none", marker=f"${r}$", ms=6 * len(str(r)) + 2, color=c,
                     transform=offset)[0] for r, c in zip(self.ids, self.colors, strict=True)]
            if labels else []
        )  # fmt: skip
        self.moving: list[Artist] = [
            *self.trails, *self.links.values(), *self.bodies, self.sensors, *self.labels,
            self.clock,
        ]  # fmt: skip
        for a in self.moving:
            a.set_animated(True)

    def _update(self, i: int) -> None:
        p = self.p
        lo = np.searchsorted(p.t, p.t[i] - self.trail)
        for k in range(len(self.ids)):
            self.trails[k].set_data(p.x[lo : i + 1, k], p.y[lo : i + 1, k])
            shown = bool(np.isfinite([p.x[i, k], p.y[i, k], p.theta[i, k]]).all())
            self.bodies[k].set_visible(shown)
            if shown:
                self.bodies[k].set_xy(triangle(p.x[i, k], p.y[i, k], p.theta[i, k], self.size))
            if self.labels:
                self.labels[k].set_visible(shown)
                self.labels[k].set_data([p.x[i, k]], [p.y[i, k]])
        for k, j in self.links_of:
            hit = bool(p.hit[i, k])
            self.links[k].set_data([p.x[i, j], p.sx[i, k]], [p.y[i, j], p.sy[i, k]])
            self.links[k].set_color("red" if hit else "0.4")
            self.links[k].set_linestyle("--" if hit else "-")
        fol = [k for k, _ in self.links_of]
        self.sensors.set_data(p.sx[i, fol], p.sy[i, fol])
        self.clock.set_text(f"t = {p.t[i]:6.2f} s")

    def draw(self, i: int) -> np.ndarray:
        """The (height, width, 3) uint8 pixels of sample i."""
        self._update(i)
        self.canvas.restore_region(self.bg)
        for a in self.moving:
            self.ax.draw_artist(a)
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


def _palette(scene: Scene, frames: np.ndarray) -> Image.Image:
    """A 256-colour palette for every frame: from a few frames spread over the run and the
    first frame with an attacked link (so the red links get their own entries)."""
    picks = list(np.linspace(0, len(frames) - 1, min(PALETTE_SAMPLES, len(frames))).astype(int))
    hit = np.flatnonzero(scene.p.hit[frames].any(axis=1))
    picks += list(hit[:1])
    montage = np.concatenate([scene.draw(int(frames[k])) for k in picks], axis=0)
    return Image.fromarray(montage).quantize(256, method=Image.Quantize.MEDIANCUT)


def _gif(scene: Scene, frames: np.ndarray, path: Path, fps: int, step: Callable) -> None:
    palette = _palette(scene, frames)

    def images() -> Iterator[Image.Image]:
        for n, i in enumerate(frames):
            rgb = Image.fromarray(scene.draw(int(i)))
            yield rgb.quantize(palette=palette, dither=Image.Dither.NONE)
            step(n + 1)

    it = images()
    first = next(it)
    with atomic_file(path) as f:
        first.save(f, format="GIF", save_all=True, append_images=it, duration=int(1000 / fps),
                   loop=0)  # fmt: skip


def _mp4(scene: Scene, frames: np.ndarray, path: Path, fps: int, step: Callable) -> None:
    with atomic_path(path) as tmp:
        _ffmpeg(scene, frames, tmp, fps, step, path)


def _ffmpeg(
    scene: Scene, frames: np.ndarray, path: Path, fps: int, step: Callable, name: Path
) -> None:
    h, w = scene.draw(int(frames[0])).shape[:2]
    cmd = [
        animation.FFMpegWriter.bin_path(), "-y", "-loglevel", "error",
        "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", str(fps), "-i", "pipe:",
        "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-pix_fmt", "yuv420p",
        "-f", "mp4", str(path),
    ]  # fmt: skip
    with subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
        assert proc.stdin is not None
        try:
            for n, i in enumerate(frames):
                proc.stdin.write(scene.draw(int(i)).tobytes())
                step(n + 1)
        except BrokenPipeError:
            pass  # ffmpeg stopped early: its message is read below
        finally:
            proc.stdin.close()
        err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    if proc.returncode != 0:
        raise AnimationError(f"{name}: ffmpeg failed ({proc.returncode}): {err.strip()}")


def _encoder(out: Path) -> Callable[[Scene, np.ndarray, Path, int, Callable], None]:
    suffix = out.suffix.lower()
    if suffix == ".gif":
        return _gif
    if suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise AnimationError(
                f"{out}: writing .mp4 needs ffmpeg, which is not installed; use a .gif name"
            )
        return _mp4
    raise AnimationError(f"{out}: unknown animation format {suffix!r} (use .gif or .mp4)")


def write_animation(
    ds: xr.Dataset,
    out: str | Path,
    fps: int = 20,
    every: int = 10,
    trail: float = 10.0,
    dpi: int = 80,
    *,
    labels: bool = True,
    progress: Progress = False,
    renderer: str = "matplotlib",
    size: tuple[int, int] = (640, 480),
) -> Animation:
    """Animate a result into `out` (.gif through Pillow, or .mp4 with ffmpeg): robots as
    oriented triangles (with their ids when `labels`), the followers' sensor points, the
    leader-follower links (red dashed while attacked) and `trail` seconds of trails; every
    `every`-th sample is a frame, shown at `fps` frames per second, in fixed axis limits that
    hold every finite pose of the run. `progress`: True for a bar on stderr, or a function
    called with the fraction of frames written. `renderer = "mujoco"` draws the robots as
    MuJoCo bodies instead, offscreen, in frames of `size` (width, height) pixels (needs the
    mujoco extra and an OpenGL backend: EGL or OSMesa; io/_animate_mujoco.py). Raises
    AnimationError for an unknown format or renderer, a missing encoder or an empty result."""
    out = Path(out)
    encode = _encoder(out)
    if ds.sizes["time"] == 0:
        raise AnimationError("the result has no samples")
    scene: Any
    if renderer == "mujoco":
        from ._animate_mujoco import MujocoScene

        scene = MujocoScene(ds, poses(ds), *size)
    elif renderer == "matplotlib":
        scene = Scene(ds, poses(ds), trail, dpi, labels)
    else:
        raise AnimationError(f"unknown renderer {renderer!r} (matplotlib or mujoco)")
    frames = frame_indices(ds.sizes["time"], every)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot write {out}: {reason(exc)}; nothing was written") from None
    if out.is_dir():
        raise AnimationError(f"{out} is a folder; give the animation file's name (.gif, .mp4)")
    span = float(scene.p.t[-1] - scene.p.t[0])
    with run_bar(f"animate {out.name}", span, progress) as on_progress:
        on_progress(0.0)
        encode(scene, frames, out, fps, lambda n: on_progress(n / len(frames)))
    return Animation(out, len(frames))
