"""Result <-> xarray.Dataset, saved to NetCDF with provenance. docs/results.md is the layout.

Dims: time [s], robot (robot ids), wheel (right, left), channel (linear, angular), field
(theta, v, omega). Follower-only variables are NaN for the root leader.

The file follows the CF conventions (1.11): every variable and coordinate has `long_name` and,
where it is a number, `units` (UDUNITS); time is the T axis; the robots are the instances of
a trajectory collection (CF chapter 9, `robot` is the `trajectory_id`). Floats are stored
zlib-compressed and bit-rounded to what the solver's tolerance resolves (io/_quantize.py,
CF section 8.4), unless `save(..., significant_bits=52)` keeps every bit.
"""

from __future__ import annotations

import contextlib
import datetime
import os
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import xarray as xr

from .. import __version__
from .._errors import ResultError
from ._atomic import write_bytes
from ._check import check_file
from ._folder import forget
from ._quantize import MANTISSA_BITS, bitround, bits_for_tolerance
from ._variables import VARIABLES, field_of

if TYPE_CHECKING:  # reading a result needs neither JAX nor the engine: imported where used
    from ..scenario._build import BuiltScenario
    from ..sim._simulate import Trajectory

CHANNELS = ("linear", "angular")
CONVENTIONS = "CF-1.8"  # the newest version the CF checker knows; quantization is from CF-1.11
# Older files wrote time as a CF time axis, which needs a reference date: a placeholder that
# plain xarray decoded into 1970 dates (and could not without cftime); read back as seconds
TIME_REFERENCE = "s since 1970-01-01 00:00:00"
LABELS = ("wheel", "channel", "field")  # stored as char arrays: the checker rejects vlen strings
QUANTIZATION = "quantization_info"  # the CF 8.4 container variable
ZLIB_LEVEL = 4  # levels above 4 save under 1 % more here and cost twice the time
CHUNK_SAMPLES = 8192  # 64 KiB of float64: one robot's (and wheel's) series per chunk


def git_commit() -> str:
    """The commit of the phalanx source tree, 'unknown' outside a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        )
        dirty = subprocess.run(
            ["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def solver_name(built) -> str:
    """How the run was integrated: the continuous engine's method, or the sampled loop's."""
    if built.sampled is None:
        return built.settings.method
    rate = float(built.hardware.control_rate)
    host = [g.plant for g in built.loop.plants if type(g.plant).stepping == "host"]
    bodies = f"{built.sampled.plant_solver} between instants"
    if host:  # bodies stepped outside JAX, through the host loop (sim/_host_loop.py)
        names = sorted({type(p).__name__ for p in host})
        others = len(host) < len(built.loop.plants)
        bodies = f"{', '.join(names)} on the host" + (f", {bodies} for the rest" if others else "")
    return f"sampled-data control at {rate:g} Hz, {bodies}"


ATTACK_VARS = ("attack_theta", "attack_v", "attack_w")  # false data as received, eq. (5)
LINK_ATTACK_FLAGS = ("dos", "replay")  # packet attacks: 1 while their window is open


def attacked_links(ds: xr.Dataset) -> np.ndarray:
    """(time, robot) bool: the follower's incoming link is attacked there: the data it holds
    carries false data, or a denial-of-service or replay window is open on the link."""
    flags = np.zeros((ds.sizes["time"], ds.sizes["robot"]), dtype=bool)
    for name in (*ATTACK_VARS, *LINK_ATTACK_FLAGS):
        if name in ds:
            a = ds[name].transpose("time", "robot").values
            flags |= np.nan_to_num(np.abs(a)) > 0
    return flags


def to_dataset(built: BuiltScenario, traj: Trajectory) -> xr.Dataset:
    """The Result of a run as a labelled Dataset (see docs/results.md)."""
    from .._disturbances import WHEELS
    from ..network._attacks import FIELDS
    from ..scenario._effects import effects_in_force
    from ..scenario._load import scenario_to_toml

    rec, loop = traj.record, built.loop
    n_t, n = traj.ts.shape[0], loop.n_robots
    fol = np.array(loop.followers)

    def per_robot(values: np.ndarray) -> np.ndarray:
        out = np.full((n_t, n, *values.shape[2:]), np.nan)
        out[:, fol] = values
        return out

    data: dict[str, tuple] = {}
    for var in VARIABLES:
        field = field_of(rec, var.source)
        if field is None:
            continue
        values = np.asarray(field)
        values = values if var.column is None else values[..., var.column]
        values = per_robot(values) if var.followers_only else values
        var_attrs = {"long_name": var.long_name, "units": var.units}
        data[var.name] = (("time", *var.dims), values, var_attrs)
    if "nearest_robot" in data:  # an internal index, shown as the robot's id
        dims, index, var_attrs = data["nearest_robot"]
        ids = np.asarray(built.robot_ids, np.float64)
        data["nearest_robot"] = (dims, ids[np.asarray(index, int)], var_attrs)
    if loop.safety is not None:
        data["radius"] = (("robot",), np.asarray(loop.safety.radius),
                          {"long_name": "body radius (a disc)", "units": "m"})  # fmt: skip
    leader = np.full(n, -1)
    leader[fol] = [built.robot_ids[k] for k in loop.leaders]
    offset = np.full(n, np.nan)
    offset[fol] = np.asarray(loop.sensor_offset)
    data["leader"] = (
        ("robot",),
        leader,
        {"long_name": "robot id of the leader (-1: root)", "units": "1"},
    )
    data["sensor_offset"] = (
        ("robot",),
        offset,
        {"long_name": "sensor offset d_j ahead of the axle", "units": "m"},
    )
    if loop.actuators is not None:
        limit = np.full(n, np.nan)
        limit[fol] = np.where(np.isfinite(loop.actuators.torque_limit),
                              np.asarray(loop.actuators.torque_limit), np.nan)  # fmt: skip
        data["torque_limit"] = (
            ("robot",),
            limit,
            {"long_name": "torque limit of each wheel (NaN: none)", "units": "N m"},
        )
    failure = traj.failure
    attrs: dict[str, str | float | int] = {
        "scenario_name": built.scenario.name,
        "scenario": scenario_to_toml(built.scenario),
        "phalanx_version": __version__,
        "git_commit": git_commit(),
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "status": "ok" if failure is None else "failed",
        "failure": "" if failure is None else failure.message(built.robot_ids),
        "t_final": built.t_final,
        "solver": solver_name(built),
        "hardware": "; ".join(effects_in_force(built.scenario, list(built.follower_ids)))
        or "ideal (exact sensors, an ideal network, motors as commanded)",
        "num_steps": traj.num_steps,
        "num_rejected_steps": traj.num_rejected,
        "solver_rtol": float(built.scenario.sim.rtol),
        "Conventions": CONVENTIONS,
        "title": f"phalanx run of scenario {built.scenario.name!r}",
        "featureType": "trajectory",
        "source": f"phalanx {__version__}",
    }
    # plain seconds, not a CF time axis (units "s since DATE", axis "T"): any xarray opens and
    # selects them as seconds, and the CF checker still finds no error (docs/results.md)
    time_attrs = {"units": "s", "long_name": "time since the start of the run"}
    coords = {
        "time": ("time", traj.ts, time_attrs),
        "robot": (
            "robot",
            np.array(built.robot_ids),
            {"long_name": "robot id", "units": "1", "cf_role": "trajectory_id"},
        ),
        "wheel": ("wheel", list(WHEELS), {"long_name": "wheel (right, left)"}),
        "channel": (
            "channel",
            list(CHANNELS),
            {"long_name": "control channel (linear: v, angular: omega)"},
        ),
        "field": ("field", list(FIELDS), {"long_name": "leader message field"}),
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


def _compressed(ds: xr.Dataset, significant_bits: int) -> tuple[xr.Dataset, dict]:
    """The Dataset as stored: float data variables bit-rounded (CF 8.4 attributes added)
    unless every bit is kept, and the zlib encoding of every data variable."""
    rounded: dict[str, xr.DataArray] = {}
    encoding: dict[str, dict] = {}
    for name, var in ds.data_vars.items():
        encoding[str(name)] = {"zlib": True, "complevel": ZLIB_LEVEL, "shuffle": True}
        if var.ndim >= 2 and var.dims[0] == "time" and var.shape[0] > 0:
            # a chunk holds one robot's series: neighbouring values are alike and compress
            # (row-major (time, robot) storage interleaves robots, which compresses 25 % worse)
            chunk = (min(var.shape[0], CHUNK_SAMPLES),) + (1,) * (var.ndim - 1)
            encoding[str(name)]["chunksizes"] = chunk
        # a variable read from a rounded file keeps no more bits than it was stored with
        nsb = min(significant_bits, int(var.attrs.get("quantization_nsb", MANTISSA_BITS)))
        if var.dtype.kind == "f" and nsb < MANTISSA_BITS:
            attrs = {**var.attrs, "quantization": QUANTIZATION, "quantization_nsb": nsb}
            rounded[str(name)] = var.copy(data=bitround(var.values, nsb)).assign_attrs(attrs)
    out = ds.assign(rounded)  # one merge: assigning 40 variables one by one took 0.15 s
    if any("quantization" in v.attrs for v in out.data_vars.values()):  # now or when read
        out[QUANTIZATION] = (
            (),
            np.int8(0),
            {
                "long_name": "how the float variables are rounded (CF 1.11, section 8.4)",
                "algorithm": "bitround",
                "implementation": f"phalanx {__version__} (io/_quantize.py)",
            },
        )
    for label in LABELS:
        if label in out.coords:
            encoding[label] = {"dtype": "S1"}
    return out, encoding


def _local_write_lock() -> contextlib.AbstractContextManager[object]:
    """While a dask.distributed client is the default, xarray guards a write with a
    distributed lock named after the target, which for an in-memory file no scheduler knows
    ("Semaphore or Lock ... not known"); the synchronous scheduler keeps the lock local."""
    if "distributed" not in sys.modules:  # no client can exist; do not import dask
        return contextlib.nullcontext()
    import dask

    return dask.config.set(scheduler="synchronous")


def save(ds: xr.Dataset, path: str | os.PathLike, *, significant_bits: int | None = None) -> Path:
    """Write NetCDF-4 (via h5netcdf), zlib-compressed and atomically: the file is built in
    memory, written to a temporary name beside `path`, fsynced and renamed (io/_atomic.py), so
    a full disk or a kill leaves an earlier file at `path` intact (OutputError, exit code 1).
    Built in memory because HDF5 does not survive a full disk under it (it has crashed the
    process); it costs one more copy of the compressed file in memory.

    `significant_bits`: mantissa bits kept per float (1..52; 52 stores every bit). The default
    keeps seven bits more than the run's solver tolerance resolves (rtol = 1e-6: 27 bits, a
    relative rounding error below 4e-9), which makes the file about a third of the lossless
    size; a Dataset without `solver_rtol` is stored losslessly.
    """
    path = Path(path)
    if significant_bits is None:
        rtol = ds.attrs.get("solver_rtol")
        significant_bits = bits_for_tolerance(float(rtol)) if rtol else MANTISSA_BITS
    if not 1 <= significant_bits <= MANTISSA_BITS:
        raise ResultError(f"significant_bits must be in 1..{MANTISSA_BITS}, got {significant_bits}")
    stored, encoding = _compressed(ds, significant_bits)
    try:
        with _local_write_lock():
            data = stored.to_netcdf(engine="h5netcdf", encoding=encoding)
    except ValueError as exc:  # e.g. text NetCDF cannot hold (an embedded NUL)
        raise ResultError(f"{path}: the result cannot be stored as NetCDF: {exc}") from None
    assert data is not None  # in memory: to_netcdf returns the bytes
    forget(path)  # a run folder's manifest no longer vouches for the file at `path`
    return write_bytes(path, data)


def load(path: str | os.PathLike) -> xr.Dataset:
    """Read a result written by `save` (fully into memory; the file is closed)."""
    with xr.open_dataset(path, engine="h5netcdf", decode_times=False) as ds:
        # the CF 8.4 container is file metadata, not a result variable; save writes it again
        ds = ds.drop_vars(QUANTIZATION, errors="ignore").load()
    for label in LABELS:  # char arrays read back as objects: the in-memory str dtype
        if label in ds.coords and ds[label].dtype == object:
            ds = ds.assign_coords({label: ds[label].copy(data=ds[label].values.astype(str))})
    if "time" in ds.coords and ds["time"].attrs.get("units") == TIME_REFERENCE:  # an older file
        ds["time"].attrs["units"] = "s"
        for old_key in ("calendar", "standard_name", "axis"):
            ds["time"].attrs.pop(old_key, None)
    return ds


def open_result(path: str | os.PathLike) -> xr.Dataset:
    """A result written by `save` or `phalanx run`, read into memory (the file is closed).

    Raises ResultError (exit code 2) naming what is wrong if the file is missing, a folder,
    not a NetCDF-4 file, not written by phalanx, lacks a variable, a dimension or every time
    sample or follower, cannot be read, or is not the file its output folder's manifest lists
    (io/_folder.py: a half-replaced or interrupted folder, a file changed since)."""
    path = Path(path)
    check_file(path)
    return read_checked(path)


def read_checked(path: Path) -> xr.Dataset:
    """The result at `path`, which `check_file` accepted: its data read and checked."""
    name = repr(str(path))
    try:
        ds = load(path)
    except Exception as exc:  # a damaged file fails in many ways inside HDF5
        raise ResultError(
            f"{name} is not a phalanx result: its data cannot be read "
            f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]})"
        ) from None
    _check_values(ds, name)
    return ds


def _check_values(ds: xr.Dataset, name: str) -> None:
    """What the metadata cannot show: followers and leaders that exist, times in order."""
    leader = np.asarray(ds["leader"].values)
    robots = set(np.asarray(ds["robot"].values).tolist())
    if leader.dtype.kind not in "iu" or not (leader >= 0).any() or not (leader < 0).any():
        raise ResultError(
            f"{name} is not a usable phalanx result: its leader variable names no follower "
            "or no root leader (-1)"
        )
    unknown = sorted(set(leader[leader >= 0].tolist()) - robots)
    if unknown:
        raise ResultError(
            f"{name} is not a phalanx result: leader names robot(s) {unknown} it does not hold"
        )
    t = np.asarray(ds["time"].values, dtype=float)
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ResultError(f"{name} is not a phalanx result: its times are not increasing")


def interrupted_result(exc: BaseException, built: BuiltScenario) -> xr.Dataset | None:
    """The samples an interrupted run computed (status "failed", "interrupted by the user"),
    from the KeyboardInterrupt the simulator raised (its `dataset`, or its `trajectory`);
    None if no chunk was finished."""
    ds = getattr(exc, "dataset", None)
    if ds is not None:
        return ds
    traj = getattr(exc, "trajectory", None)
    if traj is None or len(traj.ts) == 0:
        return None
    return to_dataset(built, traj)
