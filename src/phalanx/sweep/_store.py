"""The sweep store: one Zarr (v3) store per sweep that `xarray.open_zarr` reads as it is.

The runs of a sweep form a full-factorial array, so the store is laid out as one: every grid
axis is a dimension with its values as a coordinate (`k1` for `controller.k1`), then `sample`;
per-run results are arrays over `(*grid, sample[, follower][, trace_time])`, and the random
draws are the numeric array `draw(*grid, sample, input)`. Layout of `OUT/` (docs/sweeps.md):

    zarr.json            root group (consolidated metadata) and attributes: the sweep file,
                         fingerprint, seed, versions, ...
    k1/ sample/ ...      the arrays; every array is created, with its fill value, up front
    full/run-000003.nc   full time series of the runs that keep them (result.nc layout)
    .lock                held by the one process that writes the store (filelock)

Crash safety: Zarr writes each chunk file to a temporary name and renames it. A sweep chunk
is one Zarr chunk of every per-run array (a block of one cell's samples), and its `status`
is written last: a run whose status reads "pending" (the fill value) was not completed, and
everything of a run whose status is set is in place, whenever the writer was killed. A
resumed sweep recomputes exactly the chunks with a pending status.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import socket
import sys
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np
import xarray as xr
import zarr

from .._errors import StoreError

FORMAT = "phalanx-sweep/2"
PENDING = "pending"  # status of a run not computed yet (the fill value)
LOCK, LOCK_OWNER = ".lock", ".lock-owner"
DEPENDENCIES = (
    "jax",
    "jaxlib",
    "diffrax",
    "equinox",
    "numpy",
    "xarray",
    "zarr",
    "dask",
    "distributed",
)


def dependency_versions() -> dict[str, str]:
    out = {}
    for name in DEPENDENCIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


@dataclass(frozen=True)
class Layout:
    """The arrays of a store: its grid axes, samples, followers, metrics, inputs and traces."""

    grid_dims: tuple[str, ...]
    grid_keys: tuple[str, ...]
    grid_coords: tuple[np.ndarray, ...]
    samples: int
    chunk_size: int
    follower_ids: tuple[int, ...]
    metrics: tuple[str, ...]
    inputs: tuple[str, ...]  # expanded random keys
    trace_vars: tuple[str, ...] = ()
    trace_time: np.ndarray | None = None

    @property
    def lead(self) -> tuple[str, ...]:
        return (*self.grid_dims, "sample")

    @property
    def shape(self) -> tuple[int, ...]:
        return (*(len(c) for c in self.grid_coords), self.samples)


def is_store(path: Path) -> bool:
    return (path / "zarr.json").is_file()


def read_attrs(path: Path) -> dict:
    """The store's attributes; a StoreError if `path` is not a store this phalanx reads."""
    if not is_store(path):
        raise StoreError(f"{str(path)!r} is not a phalanx sweep store (no zarr.json)")
    try:  # read the JSON itself: opening the group would list folders that are not Zarr
        attrs = json.loads((path / "zarr.json").read_text()).get("attributes", {})
    except (OSError, ValueError) as exc:
        raise StoreError(f"{str(path)!r}: unreadable zarr.json: {exc}") from None
    found = attrs.get("format")
    if found != FORMAT:
        if isinstance(found, str) and found.startswith("phalanx-sweep/"):
            raise StoreError(
                f"{str(path)!r} was written by an older phalanx (store format {found!r}; this "
                f"one reads {FORMAT!r}); run the sweep again into a new --out"
            )
        raise StoreError(f"{str(path)!r} is not a phalanx sweep store (format {found!r})")
    return attrs


# ----------------------------------------------------------------- the lock
@contextlib.contextmanager
def locked(path: Path) -> Iterator[None]:
    """Hold the store's lock (creating the folder) while the block runs: one writer at a
    time. The lock is the operating system's (flock), so it dies with its process."""
    from filelock import FileLock, Timeout

    path.mkdir(parents=True, exist_ok=True)
    lock = FileLock(str(path / LOCK), timeout=0)
    try:
        lock.acquire()
    except Timeout:
        raise StoreError(
            f"{str(path)!r} is in use by another sweep ({_holder(path)}); wait for it to "
            "finish or stop it (the lock goes with that process)"
        ) from None
    owner = path / LOCK_OWNER
    try:
        owner.write_text(
            json.dumps(
                {
                    "pid": os.getpid(),
                    "host": socket.gethostname(),
                    "since": datetime.datetime.now().isoformat(timespec="seconds"),
                    "command": " ".join(sys.argv),
                }
            )
        )
        yield
    finally:
        owner.unlink(missing_ok=True)
        lock.release()


def _holder(path: Path) -> str:
    try:
        who = json.loads((path / LOCK_OWNER).read_text())
        return f"pid {who['pid']} on {who['host']} since {who['since']}: {who['command']}"
    except (OSError, ValueError, KeyError):
        return "holder unknown"


def foreign_entries(path: Path) -> list[str]:
    """What a folder holds besides the lock files (a new store must start empty)."""
    if not path.is_dir():
        return []
    return sorted(p.name for p in path.iterdir() if p.name not in (LOCK, LOCK_OWNER))


# ----------------------------------------------------------------- writing
def create(
    path: Path, layout: Layout, attrs: dict, draws: np.ndarray, overrides: Sequence[Sequence[str]]
) -> None:
    """Lay out every array of a new store (results at their fill values), with the runs'
    draws (n_runs, inputs) and `--set` overrides, which the plan fixes in advance."""
    path.mkdir(parents=True, exist_ok=True)
    attrs = {"format": FORMAT, **attrs}
    group = zarr.open_group(str(path), mode="w", zarr_format=3, attributes=attrs)
    _coordinates(group, layout)
    lead, shape = layout.lead, layout.shape
    per_cell = (*(1,) * len(layout.grid_dims), layout.samples)  # chunks of what the plan fixes
    runs = np.arange(int(np.prod(shape)), dtype=np.int64).reshape(shape)
    _array(group, "run", lead, runs, per_cell, long_name="run index")
    n_over = len(overrides[0]) if len(overrides) else 0
    over = np.array([list(o) for o in overrides], dtype=object).reshape(*shape, n_over)
    _array(group, "overrides", (*lead, "override"), over, (*per_cell, max(n_over, 1)),
           long_name="the run's --set overrides of base_scenario")  # fmt: skip
    if layout.inputs:
        _array(group, "draw", (*lead, "input"), draws.reshape(*shape, -1),
               (*per_cell, len(layout.inputs)), long_name="random draw of each input")  # fmt: skip
    _results(group, layout)
    with warnings.catch_warnings():  # "not in the Zarr v3 spec": xarray reads it all the same
        warnings.simplefilter("ignore")
        zarr.consolidate_metadata(str(path))
    (path / "full").mkdir(exist_ok=True)


def _coordinates(group, layout: Layout) -> None:
    for dim, key, values in zip(
        layout.grid_dims, layout.grid_keys, layout.grid_coords, strict=True
    ):
        _array(group, dim, (dim,), values, long_name=f"grid axis {key}", sweep_key=key)
    _array(group, "sample", ("sample",), np.arange(layout.samples),
           long_name="sample index within a grid cell")  # fmt: skip
    ids = np.array(layout.follower_ids, np.int64)
    _array(group, "follower", ("follower",), ids, long_name="follower robot id")
    if layout.inputs:
        inputs = np.array(layout.inputs, dtype=object)
        _array(group, "input", ("input",), inputs, long_name="random input (scenario key)")
    cells = np.arange(int(np.prod(layout.shape[:-1]))).reshape(layout.shape[:-1])
    _array(group, "cell", layout.grid_dims, cells, long_name="grid cell index")
    if layout.trace_time is not None:
        _array(group, "trace_time", ("trace_time",), layout.trace_time, units="s",
               long_name="time of the decimated traces")  # fmt: skip


def _results(group, layout: Layout) -> None:
    """The per-run results at their fill values, one Zarr chunk per sweep chunk (a block of
    `chunk_size` samples of one cell), written chunk by chunk."""
    from ..analysis._metrics import COMPARISON_COLUMNS, UNITS
    from ..io._variables import VARIABLES

    lead, shape, n_f = layout.lead, layout.shape, len(layout.follower_ids)
    chunks = (*(1,) * len(layout.grid_dims), layout.chunk_size)
    common = {"coordinates": "run cell"}
    for name in layout.metrics:
        label = COMPARISON_COLUMNS.get(name, (name, ""))[0]
        _empty(group, name, (*lead, "follower"), (*shape, n_f), (*chunks, n_f), np.nan,
               units=UNITS.get(name, "1"), long_name=f"{label} per follower", **common)  # fmt: skip
    units = {v.name: v.units for v in VARIABLES}
    if layout.trace_time is not None:
        n_t = len(layout.trace_time)
        for v in layout.trace_vars:
            _empty(group, f"trace_{v}", (*lead, "trace_time", "follower"), (*shape, n_t, n_f),
                   (*chunks, n_t, n_f), np.nan, units=units.get(v, "1"),
                   long_name=f"{v}, decimated", **common)  # fmt: skip
    _empty(group, "num_steps", lead, shape, chunks, -1,
           long_name="accepted solver steps (-1: not computed yet)", **common)  # fmt: skip
    _empty(group, "error", lead, shape, chunks, "", long_name="why the run failed", **common)
    _empty(group, "status", lead, shape, chunks, PENDING,
           long_name="ok, failed, invalid, or pending (not computed yet)", **common)  # fmt: skip


STRING = np.dtypes.StringDType()


def _array(group, name, dims, data, chunks=None, **attrs) -> None:
    """An array written at once (coordinates, what the plan fixes), with xarray's dim names."""
    data = np.asarray(data)
    kind = STRING if data.dtype.kind in "OUT" else data.dtype
    arr = group.create_array(
        name, shape=data.shape, chunks=chunks or data.shape or "auto", dtype=kind,
        fill_value=_zero(kind), dimension_names=tuple(dims), attributes=attrs,
    )  # fmt: skip
    if data.size:
        arr[...] = data.astype(kind)


def _empty(group, name, dims, shape, chunks, fill, **attrs) -> None:
    """An array at its fill value until chunks write it (the fill value means "not yet")."""
    kind = STRING if isinstance(fill, str) else np.dtype(type(fill))
    group.create_array(
        name, shape=shape, chunks=chunks, dtype=kind, fill_value=fill,
        dimension_names=tuple(dims), attributes=attrs,
    )  # fmt: skip


def _zero(kind):
    return "" if kind == STRING else 0


def chunk_region(layout_shape: Sequence[int], runs: Sequence[int]) -> tuple[slice, ...]:
    """The store region of consecutive runs of one cell: (grid index..., sample slice)."""
    samples = layout_shape[-1]
    cell, first = divmod(int(runs[0]), samples)
    grid = np.unravel_index(cell, tuple(layout_shape[:-1])) if len(layout_shape) > 1 else ()
    return (*(slice(int(i), int(i) + 1) for i in grid), slice(first, first + len(runs)))


def write_chunk(path: Path, ds: xr.Dataset, full: dict[int, xr.Dataset]) -> None:
    """Write one chunk's runs (dim `run`): its full series, its results, its status last."""
    from ..io._results import save

    for run, fds in full.items():
        # lossless: a kept series is compared with replays bit for bit
        save(fds, path / "full" / f"run-{run:06d}.nc", significant_bits=52)
    group = zarr.open_group(str(path), mode="r+")
    status = _array_of(group, "status")
    region = chunk_region(status.shape, ds.run.values)
    grid_ones = (1,) * (status.ndim - 1)
    names = [str(n) for n in ds.data_vars if n != "status" and str(n) in group]
    for name in [*names, "status"]:  # status last: it marks the chunk complete
        values = ds[name].values
        if values.dtype.kind in "OUT":
            values = values.astype(STRING)
        _array_of(group, name)[region] = values.reshape(*grid_ones, *values.shape)


def _array_of(group: zarr.Group, name: str) -> zarr.Array:
    node = group[name]
    if not isinstance(node, zarr.Array):
        raise StoreError(f"{name!r} of the sweep store is not an array")
    return node


def completed_chunks(path: Path, chunks_per_cell: int) -> set[int]:
    """Chunk ids whose runs all have a status (chunk = cell * chunks_per_cell + block)."""
    status = _array_of(zarr.open_group(str(path), mode="r"), "status")
    done = np.asarray(status[...] != PENDING).reshape(-1, status.shape[-1])
    size = status.chunks[-1]
    return {
        cell * chunks_per_cell + b
        for cell in range(done.shape[0])
        for b in range(chunks_per_cell)
        if done[cell, b * size : (b + 1) * size].all()
    }


def clean_partial(path: Path) -> None:
    """Remove the temporary files of writes a killed process left behind."""
    for p in path.rglob("*.partial"):
        p.unlink(missing_ok=True)


# ----------------------------------------------------------------- reading
def open_grid(path: Path) -> xr.Dataset:
    """The store as `xarray.open_zarr` gives it (dims: grid axes, sample, ...), in memory."""
    read_attrs(path)
    with xr.open_zarr(str(path), chunks=None) as ds:
        return ds.load()


def open_runs(path: Path) -> xr.Dataset:
    """Every completed run of the store along one dim `run` (sorted), with its grid values,
    sample and cell as coordinates along `run` (in memory)."""
    attrs = read_attrs(path)
    grid = open_grid(path)
    lead = (*attrs["grid_dims"], "sample")
    n = int(np.prod([grid.sizes[d] for d in lead]))

    def flat(var: xr.DataArray) -> xr.Variable:
        var = var.transpose(*lead, ...)
        values = var.values.reshape(n, *var.shape[len(lead) :])
        if values.dtype.kind in "OT":  # numpy's variable-width strings, as plain str
            values = np.array(values.tolist(), dtype=str).reshape(values.shape)
        return xr.Variable(("run", *var.dims[len(lead) :]), values, var.attrs)

    along = {d: flat(grid[d].broadcast_like(grid.run)) for d in (*lead, "cell")}
    data = {name: flat(v) for name, v in grid.data_vars.items()}
    keep = [c for c in grid.coords if c not in (*lead, "run", "cell")]
    ds = xr.Dataset(data, coords={"run": flat(grid.run), **along, **{c: grid[c] for c in keep}})
    ds = ds.isel(run=ds.status.values != PENDING)
    if not ds.sizes["run"]:
        raise StoreError(f"{str(path)!r} holds no completed run yet")
    return ds.sortby("run")


def bits(a) -> np.ndarray:
    """float64 array as int64 bit patterns (for exact comparisons, NaN included)."""
    return np.ascontiguousarray(np.asarray(a, np.float64)).view(np.int64)
