"""Result <-> xarray.Dataset, saved to NetCDF with provenance. docs/results.md is the layout.

Dims: time [s], robot (robot ids), wheel (right, left), channel (linear, angular), field
(theta, v, omega). Follower-only variables are NaN for the root leader.
"""

from __future__ import annotations

import datetime
import os
import subprocess
from pathlib import Path

import numpy as np
import xarray as xr

from .. import __version__
from .._disturbances import WHEELS
from .._errors import ResultError
from ..network._attacks import FIELDS
from ..scenario._build import BuiltScenario
from ..scenario._load import scenario_to_toml
from ..sim._simulate import Trajectory
from ._variables import VARIABLES, field_of

CHANNELS = ("linear", "angular")


def git_commit() -> str:
    """The commit of the phalanx source tree, 'unknown' outside a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"],
            capture_output=True, text=True, timeout=5, check=True,
        )  # fmt: skip
        dirty = subprocess.run(
            ["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=5,
        ).stdout.strip()  # fmt: skip
        return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def to_dataset(built: BuiltScenario, traj: Trajectory) -> xr.Dataset:
    """The Result of a run as a labelled Dataset (see docs/results.md)."""
    rec, loop = traj.record, built.loop
    n_t, n = traj.ts.shape[0], loop.n_robots
    fol = np.array(loop.followers)

    def per_robot(values: np.ndarray) -> np.ndarray:
        out = np.full((n_t, n, *values.shape[2:]), np.nan)
        out[:, fol] = values
        return out

    data: dict[str, tuple] = {}
    for var in VARIABLES:
        values = np.asarray(field_of(rec, var.source))
        values = values if var.column is None else values[..., var.column]
        values = per_robot(values) if var.followers_only else values
        attrs: dict[str, str | float | int] = {
            "long_name": var.long_name,
            **({"units": var.units} if var.units else {}),
        }
        data[var.name] = (("time", *var.dims), values, attrs)
    leader = np.full(n, -1)
    leader[fol] = [built.robot_ids[k] for k in loop.leaders]
    offset = np.full(n, np.nan)
    offset[fol] = np.asarray(loop.sensor_offset)
    data["leader"] = (("robot",), leader, {"long_name": "robot id of the leader (-1: root)"})
    data["sensor_offset"] = (("robot",), offset, {"units": "m", "long_name": "d_j"})
    failure = traj.failure
    attrs = {
        "scenario_name": built.scenario.name,
        "scenario": scenario_to_toml(built.scenario),
        "phalanx_version": __version__,
        "git_commit": git_commit(),
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "status": "ok" if failure is None else "failed",
        "failure": "" if failure is None else failure.message(built.robot_ids),
        "t_final": built.t_final,
        "solver": built.settings.method,
        "num_steps": traj.num_steps,
        "num_rejected_steps": traj.num_rejected,
    }
    coords = {
        "time": ("time", traj.ts, {"units": "s"}),
        "robot": ("robot", np.array(built.robot_ids)),
        "wheel": ("wheel", list(WHEELS)),
        "channel": ("channel", list(CHANNELS)),
        "field": ("field", list(FIELDS)),
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


def save(ds: xr.Dataset, path: str | os.PathLike) -> Path:
    """Write NetCDF (via h5netcdf): first to a temporary name, then renamed into place."""
    path = Path(path)
    tmp = path.with_name(path.name + ".partial")
    ds.to_netcdf(tmp, engine="h5netcdf")
    tmp.replace(path)
    return path


def load(path: str | os.PathLike) -> xr.Dataset:
    """Read a result written by `save` (fully into memory; the file is closed)."""
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        return ds.load()


# what every reader of a result needs (docs/results.md); checked by open_result
REQUIRED = ("x", "y", "theta", "leader")


def open_result(path: str | os.PathLike) -> xr.Dataset:
    """A result written by `save` or `phalanx run`, read into memory (the file is closed).
    Raises ResultError if the file is missing, unreadable or not a phalanx result."""
    path = Path(path)
    if not path.is_file():
        raise ResultError(f"{str(path)!r}: no such result file")
    try:
        ds = load(path)
    except (OSError, ValueError) as exc:
        raise ResultError(f"{str(path)!r} is not a phalanx result (NetCDF): {exc}") from None
    missing = [v for v in REQUIRED if v not in ds.variables]
    if missing or "time" not in ds.dims:
        what = ", ".join(missing) if missing else "time axis"
        raise ResultError(f"{str(path)!r} is not a phalanx result: it has no {what}")
    return ds
