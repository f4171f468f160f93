"""Frames of a result rendered by MuJoCo (`phalanx animate --renderer mujoco`): every robot of
the run as the MuJoCo body of plants/_mujoco.py, at the recorded poses, drawn offscreen.

Any result can be drawn so (a torque-plant run too: the bodies are built from each robot's
physical parameters); the wheels turn with the recorded speed. Rendering needs an OpenGL
backend without a window (EGL or OSMesa): without one, a MujocoMissing error names the packages
to install.
"""

from __future__ import annotations

import tomllib
from typing import NamedTuple

import numpy as np
import xarray as xr

from ..plants._mujoco import NQ, NV, MujocoState, MujocoWorld, fleet_mjcf
from ..robots._dynamics import RobotParams
from ._animate import Poses


class MujocoScene:
    """Duck-types io/_animate.Scene for the encoders: `draw(i)` and the poses `p`."""

    def __init__(self, ds: xr.Dataset, p: Poses, width: int, height: int) -> None:
        self.p = p
        self.width, self.height = width, height
        params = _robot_params(ds)
        self.world = MujocoWorld(fleet_mjcf(params, 1.0), 1e-3)
        self.radius = np.asarray(params.r, np.float64)
        pose = ds["x"].values, ds["y"].values, ds["theta"].values
        self.pose = np.stack(pose, -1)  # (T, N, 3)
        speed = np.nan_to_num(ds["v"].values) / self.radius  # wheels turn with v (one angle)
        t = ds["time"].values
        dt = np.diff(t, prepend=t[0])
        self.wheel = np.cumsum(speed * dt[:, None], axis=0)

    def draw(self, i: int) -> np.ndarray:
        """The (height, width, 3) uint8 pixels of sample i."""
        n = self.pose.shape[1]
        qpos = np.zeros((n, NQ))
        x, y, th = (np.nan_to_num(self.pose[i, :, k]) for k in range(3))
        qpos[:, 0], qpos[:, 1], qpos[:, 2] = x, y, self.radius
        qpos[:, 3], qpos[:, 6] = np.cos(th / 2), np.sin(th / 2)
        qpos[:, 7] = qpos[:, 8] = self.wheel[i]
        state = MujocoState(qpos=qpos, qvel=np.zeros((n, NV)))  # type: ignore[arg-type]
        return self.world.render(state, self.width, self.height)

    def close(self) -> None:
        self.world.close()


class _Size(NamedTuple):
    width: int
    height: int


def _robot_params(ds: xr.Dataset) -> RobotParams:
    """Every robot's physical parameters (robot_params merged with its params) from the
    resolved scenario the result carries."""
    from ..scenario._load import load_scenario

    scn = load_scenario(tomllib.loads(ds.attrs["scenario"]))
    rows = []
    for robot in scn.robots:
        own = {k: v for k, v in robot.params.model_dump().items() if v is not None}
        rows.append(scn.robot_params.model_copy(update=own))
    names = RobotParams.__annotations__
    return RobotParams(
        **{k: np.asarray([float(getattr(r, k)) for r in rows], np.float64) for k in names}  # type: ignore[arg-type]
    )
