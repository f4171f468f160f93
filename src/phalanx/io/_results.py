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

CHANNELS = ("linear", "angular")

_FOLLOWER_SCALARS = {  # name -> (Record field, column or None, units, description)
    "l": ("l", None, "m", "leader-follower distance, eq. (1)"),
    "phi": ("phi", None, "rad", "bearing angle phi_ij, eq. (1)"),
    "psi": ("psi", None, "rad", "relative angle psi_ij = phi_ij + theta_i - theta_j"),
    "l_d": ("l_d", None, "m", "desired distance"),
    "psi_d": ("psi_d", None, "rad", "desired angle"),
    "e1": ("e1", None, "m", "distance error l - l_d, eq. (7)"),
    "e2": ("e2", None, "rad", "angle error psi - psi_d wrapped to (-pi, pi], eq. (8)"),
    "e3": ("e3", None, "rad", "orientation error theta_r - theta, eq. (9)"),
    "theta_r": ("theta_r", None, "rad", "reference orientation, eq. (16)"),
    "a_hat_v": ("a_hat", 0, "m/s", "estimate of the bound on the v attack, eq. (18)"),
    "a_hat_w": ("a_hat", 1, "rad/s", "estimate of the bound on the omega attack, eq. (18)"),
    "attack_theta": ("attack", 0, "rad", "false data added to the received leader heading"),
    "attack_v": ("attack", 1, "m/s", "false data added to the received leader v, eq. (5)"),
    "attack_w": ("attack", 2, "rad/s", "false data added to the received leader omega, eq. (5)"),
    "received_theta": ("received", 0, "rad", "leader heading as received"),
    "received_v": ("received", 1, "m/s", "leader v as received, eq. (5)"),
    "received_w": ("received", 2, "rad/s", "leader omega as received, eq. (5)"),
}
_FOLLOWER_WHEEL = {
    "tau": ("tau", "N m", "wheel torques (right, left), eq. (23)"),
    "tau_d": ("tau_d", "N m", "disturbance torques, eq. (3)"),
}
_FOLLOWER_CHANNEL = {
    "alpha": ("alpha", "virtual control (v, omega), eq. (15)"),
    "alpha_f": ("alpha_f", "DSC-filtered virtual control"),
    "e4": ("e4", "velocity error v - alpha_f, eq. (10)"),
    "rbf_out": ("rbf_out", "RBFN outputs W_1^T Phi, W_2^T Phi, eq. (23)"),
    "W_norm": ("W_norm", "norms of the RBFN weight vectors W_1, W_2"),
}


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
    for k, name in enumerate(("x", "y", "theta")):
        data[name] = (("time", "robot"), rec.pose[:, :, k], {"units": ("m", "m", "rad")[k]})
    data["v"] = (("time", "robot"), rec.velocity[:, :, 0], {"units": "m/s"})
    data["omega"] = (("time", "robot"), rec.velocity[:, :, 1], {"units": "rad/s"})
    for name, (field, col, units, desc) in _FOLLOWER_SCALARS.items():
        values = getattr(rec, field)
        values = values if col is None else values[..., col]
        data[name] = (("time", "robot"), per_robot(values), {"units": units, "long_name": desc})
    for name, (field, units, desc) in _FOLLOWER_WHEEL.items():
        data[name] = (
            ("time", "robot", "wheel"),
            per_robot(getattr(rec, field)),
            {"units": units, "long_name": desc},
        )
    for name, (field, desc) in _FOLLOWER_CHANNEL.items():
        data[name] = (
            ("time", "robot", "channel"),
            per_robot(getattr(rec, field)),
            {"long_name": desc},
        )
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
