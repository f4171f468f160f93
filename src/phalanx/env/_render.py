"""Frames of an episode, drawn with matplotlib: every robot's true pose, the leader, the
formation's links (each follower to its leader); the root leader red, the agents' followers
orange, the others blue. "rgb_array" draws
off screen (Agg) and returns an (H, W, 3) uint8 frame; "human" shows the same drawing in a
window, which needs a display and an interactive matplotlib backend (refused otherwise)."""

from __future__ import annotations

import os
import sys
from collections import deque
from typing import Any

import numpy as np

from .._errors import EnvError
from ..scenario._build import BuiltScenario

RENDER_MODES = ("human", "rgb_array")
FRAME_SIZE = (480, 480)  # (width, height) [pixels] of an rgb_array frame
_DPI = 96
_TRAIL = 200  # samples of each robot's path drawn behind it


def display_available() -> bool:
    """Whether a window can be opened here: a display on Linux and other X11/Wayland systems
    (DISPLAY or WAYLAND_DISPLAY set); macOS and Windows always have one."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def render_modes() -> list[str]:
    """The render modes this machine offers (no "human" without a display)."""
    return [m for m in RENDER_MODES if m != "human" or display_available()]


def check_render_mode(render_mode: str | None) -> str | None:
    """`render_mode`, checked: None, "rgb_array", or "human" where a window can open."""
    if render_mode is None or render_mode == "rgb_array":
        return render_mode
    if render_mode != "human":
        raise EnvError(f"render_mode must be None, 'rgb_array' or 'human', got {render_mode!r}")
    if not display_available():
        raise EnvError(
            "render_mode='human' opens a window, and there is no display here (DISPLAY and "
            "WAYLAND_DISPLAY are not set): use render_mode='rgb_array' for frames as arrays"
        )
    import matplotlib.pyplot as plt  # selects matplotlib's backend, as a window needs
    from matplotlib.backends import BackendFilter, backend_registry

    backend = plt.get_backend().lower()
    if backend in backend_registry.list_builtin(BackendFilter.NON_INTERACTIVE):
        raise EnvError(
            f"render_mode='human' needs an interactive matplotlib backend, and this process "
            f"has {backend!r} (no GUI toolkit found, or MPLBACKEND set): use "
            "render_mode='rgb_array', or install a GUI toolkit (tkinter, PyQt)"
        )
    return render_mode


class Renderer:
    """Draws one scenario's fleet; `agents` are the follower slots the agents drive."""

    def __init__(self, built: BuiltScenario, agents: tuple[int, ...], mode: str,
                 fps: float) -> None:  # fmt: skip
        loop = built.loop
        self.mode, self.fps = mode, fps
        self.root = loop.root
        self.links = list(zip(loop.followers, loop.leaders, strict=True))  # (follower, leader)
        self.agents = {loop.followers[s] for s in agents}
        self.ids = built.robot_ids
        self._trails: list[deque] = [deque(maxlen=_TRAIL) for _ in self.ids]
        self._figure: Any = None
        self._canvas: Any = None

    def reset(self) -> None:
        """A new episode: the paths start anew."""
        for trail in self._trails:
            trail.clear()

    def add(self, poses: np.ndarray) -> None:
        """Record the fleet's poses (N, 3) of a new sample (the paths drawn behind robots)."""
        for trail, pose in zip(self._trails, poses, strict=True):
            trail.append(pose[:2].copy())

    def frame(self, poses: np.ndarray, caption: str) -> np.ndarray:
        """The fleet at `poses` as an (H, W, 3) uint8 image."""
        fig = self._figure_for("rgb_array")
        self._draw(fig, poses, caption)
        self._canvas.draw()
        return np.asarray(self._canvas.buffer_rgba())[:, :, :3].copy()

    def show(self, poses: np.ndarray, caption: str) -> None:
        """The fleet at `poses` in the window (opened on first use), paced to `fps`."""
        import matplotlib.pyplot as plt

        fig = self._figure_for("human")
        self._draw(fig, poses, caption)
        fig.canvas.draw_idle()
        plt.pause(1.0 / self.fps)

    def close(self) -> None:
        if self._figure is not None and self.mode == "human":
            import matplotlib.pyplot as plt

            plt.close(self._figure)
        self._figure = self._canvas = None

    def _figure_for(self, mode: str) -> Any:
        if self._figure is not None:
            return self._figure
        size = (FRAME_SIZE[0] / _DPI, FRAME_SIZE[1] / _DPI)
        if mode == "human":
            import matplotlib.pyplot as plt

            self._figure = plt.figure("phalanx", figsize=size, dpi=_DPI)
            plt.ion()
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self._figure = Figure(figsize=size, dpi=_DPI)
            self._canvas = FigureCanvasAgg(self._figure)
        return self._figure

    def _draw(self, fig: Any, poses: np.ndarray, caption: str) -> None:
        fig.clear()
        ax = fig.add_axes((0.1, 0.08, 0.86, 0.84))
        xy = poses[:, :2]
        finite = np.all(np.isfinite(xy), axis=1)
        shown = xy[finite] if finite.any() else np.zeros((1, 2))
        centre = 0.5 * (shown.min(axis=0) + shown.max(axis=0))
        half = max(0.5 * float(np.max(shown.max(axis=0) - shown.min(axis=0))) * 1.25, 2.0)
        size = 0.05 * half  # [m] a robot's marker
        for k, trail in enumerate(self._trails):
            if len(trail) > 1:
                path = np.asarray(trail)
                ax.plot(path[:, 0], path[:, 1], color=self._colour(k), lw=0.8, alpha=0.35)
        for f, leader in self.links:
            ax.plot(*xy[[f, leader]].T, color="0.55", lw=1.0, ls="--", zorder=1)
        for k, (x, y, theta) in enumerate(poses):
            if not finite[k]:
                continue
            nose = np.array([np.cos(theta), np.sin(theta)])
            side = np.array([-nose[1], nose[0]])
            tri = np.array([xy[k] + 1.6 * size * nose, xy[k] - size * nose + 0.8 * size * side,
                            xy[k] - size * nose - 0.8 * size * side])  # fmt: skip
            ax.fill(tri[:, 0], tri[:, 1], color=self._colour(k), zorder=3)
            ax.annotate(str(self.ids[k]), (x, y), xytext=(5, 5), textcoords="offset points",
                        fontsize=8, zorder=4)  # fmt: skip
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]", fontsize=8)
        ax.set_ylabel("y [m]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_title(caption, fontsize=9)

    def _colour(self, k: int) -> str:
        if k == self.root:
            return "tab:red"
        return "tab:orange" if k in self.agents else "tab:blue"
