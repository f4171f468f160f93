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

    manifest.json        what the store holds, with a sha256 of every file (_manifest.py)

Crash safety: Zarr writes each chunk file to a temporary name and renames it. A sweep chunk
is one Zarr chunk of every per-run array (a block of one cell's samples); once all its files are
in place, its entry (the hash of each file) goes into the manifest, which is itself replaced
atomically. A chunk is complete when the manifest lists it, whenever the writer was killed;
`--resume` recomputes the chunks it does not list and those whose files no longer match, and
readers refuse a store whose listed files do not match, naming the chunk and the file.
"""

from __future__ import annotations

import contextlib
import datetime
import itertools
import json
import os
import shutil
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
from . import _manifest as manifest

FORMAT = "phalanx-sweep/3"  # 3: with manifest.json (2 had none, so damage went unseen)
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
        if (path / manifest.NAME).is_file():
            raise lost_root(path)
        raise StoreError(f"{str(path)!r} is not a phalanx sweep store (no zarr.json)")
    try:  # read the JSON itself: opening the group would list folders that are not Zarr
        attrs = json.loads((path / "zarr.json").read_text()).get("attributes", {})
    except (OSError, ValueError) as exc:
        raise StoreError(f"{str(path)!r}: unreadable zarr.json: {exc}") from None
    if not isinstance(attrs, dict):
        raise StoreError(f"{str(path)!r}: unreadable zarr.json: its attributes are not a table")
    found = attrs.get("format")
    if found != FORMAT:
        if found == "phalanx-sweep/2":
            raise StoreError(
                f"{str(path)!r} was written by an older phalanx (store format {found!r}, "
                "without the checksums that show whether it is complete and intact; this one "
                f"reads {FORMAT!r}); run the sweep again into a new --out "
                "(xarray.open_zarr still opens the old store as it is)"
            )
        if isinstance(found, str) and found.startswith("phalanx-sweep/"):
            raise StoreError(
                f"{str(path)!r} was written by an older phalanx (store format {found!r}; this "
                f"one reads {FORMAT!r}); run the sweep again into a new --out"
            )
        raise StoreError(f"{str(path)!r} is not a phalanx sweep store (format {found!r})")
    return attrs


def lost_root(path: Path) -> StoreError:
    return StoreError(
        f"{str(path)!r} is damaged: zarr.json (the store's metadata) is missing; run the sweep "
        "again into a new --out"
    )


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
    results = _results(group, layout)
    with warnings.catch_warnings():  # "not in the Zarr v3 spec": xarray reads it all the same
        warnings.simplefilter("ignore")
        zarr.consolidate_metadata(str(path))
    (path / "full").mkdir(exist_ok=True)
    fixed = ["zarr.json"]
    for name, arr in zarr.open_group(str(path), mode="r").arrays():
        fixed.append(f"{name}/zarr.json")
        if name not in results:
            fixed += [f"{name}/{arr.metadata.encode_chunk_key(c)}" for c in _chunk_grid(arr)]
    manifest.save(path, manifest.new(FORMAT, results, manifest.states(path, fixed)))


def _chunk_grid(arr: zarr.Array) -> Iterator[tuple[int, ...]]:
    return itertools.product(*(range(n) for n in arr.cdata_shape))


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


def _results(group, layout: Layout) -> list[str]:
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
    traces = [f"trace_{v}" for v in layout.trace_vars] if layout.trace_time is not None else []
    return [*layout.metrics, *traces, "num_steps", "error", "status"]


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


def write_chunk(path: Path, ds: xr.Dataset, full: dict[int, xr.Dataset]) -> int:
    """Write one chunk's runs (dim `run`): its full series, its results (status last), then its
    entry in the manifest, which makes it complete. Returns the chunk's id."""
    from ..io._results import save

    entry: dict[str, str | None] = {}
    for run, fds in full.items():
        # lossless: a kept series is compared with replays bit for bit
        part = f"full/run-{run:06d}.nc"
        save(fds, path / part, significant_bits=52)
        entry[part] = manifest.file_state(path / part)
    group = zarr.open_group(str(path), mode="r+")
    status = _array_of(group, "status")
    runs = [int(r) for r in ds.run.values]
    region = chunk_region(status.shape, runs)
    grid_ones = (1,) * (status.ndim - 1)
    names = [str(n) for n in ds.data_vars if n != "status" and str(n) in group]
    for name in [*names, "status"]:  # status last: a plain Zarr reader sees it as "complete"
        arr = _array_of(group, name)
        part = f"{name}/{arr.metadata.encode_chunk_key(_chunk_coords(arr, region))}"
        _remove(path / part)  # a stale file or a stray folder where the chunk goes
        values = ds[name].values
        if values.dtype.kind in "OUT":
            values = values.astype(STRING)
        arr[region] = values.reshape(*grid_ones, *values.shape)
        entry[part] = manifest.file_state(path / part)
    chunk = chunk_id(status, region)
    current = manifest.load(path)
    current["chunks"][str(chunk)] = {"runs": [runs[0], runs[-1]], "files": entry}
    manifest.save(path, current)
    return chunk


def _chunk_coords(arr: zarr.Array, region: tuple[slice, ...]) -> tuple[int, ...]:
    lead = tuple(int(r.start) // int(c) for r, c in zip(region, arr.chunks, strict=False))
    return (*lead, *(0,) * (arr.ndim - len(region)))


def chunk_id(status: zarr.Array, region: tuple[slice, ...]) -> int:
    """The sweep chunk of a region: cell * chunks_per_cell + block (as SweepPlan numbers it)."""
    per_cell = -(-status.shape[-1] // status.chunks[-1])
    grid = tuple(int(r.start) for r in region[:-1])
    cell = int(np.ravel_multi_index(grid, status.shape[:-1])) if grid else 0
    return cell * per_cell + int(region[-1].start) // status.chunks[-1]


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    else:
        path.unlink(missing_ok=True)


def _array_of(group: zarr.Group, name: str) -> zarr.Array:
    node = group[name]
    if not isinstance(node, zarr.Array):
        raise StoreError(f"{name!r} of the sweep store is not an array")
    return node


def completed_chunks(path: Path, chunks_per_cell: int | None = None) -> set[int]:
    """Ids of the chunks the manifest lists as complete (none while it is not written yet).
    Whether their files are intact is `damage`'s question."""
    del chunks_per_cell  # the manifest numbers the chunks itself
    try:
        return {int(k) for k in manifest.load(path)["chunks"]}
    except StoreError:
        return set()


def complete_runs(path: Path) -> list[int]:
    """The runs of the chunks the manifest lists (as completed_chunks: unverified)."""
    chunks = manifest.load(path)["chunks"].values()
    return sorted(r for e in chunks for r in range(int(e["runs"][0]), int(e["runs"][1]) + 1))


def damage(path: Path) -> list[manifest.Damage]:
    """Every file of the store that differs from the manifest (a StoreError without one)."""
    return manifest.verify(path, manifest.load(path))


def verified(path: Path, attrs: dict) -> dict:
    """The manifest of an intact store; a StoreError naming the first damage otherwise, and
    what to do about it."""
    found = damage(path)
    if found:
        source = attrs.get("sweep_source") or "SWEEP_FILE"
        raise StoreError(
            f"{manifest.describe(path, found)}; `phalanx sweep {source} --out {path} "
            "--resume` recomputes what is damaged"
        )
    return manifest.load(path)


def forget_chunks(path: Path, chunks: set[int]) -> None:
    """Take chunks off the manifest (they will be recomputed)."""
    current = manifest.load(path)
    for c in chunks:
        current["chunks"].pop(str(c), None)
    manifest.save(path, current)


def computed_anything(path: Path) -> bool:
    """Whether any chunk of results was ever written (a store without its manifest: was it
    only interrupted while it was created?)."""
    return any(p.is_file() for p in (path / "status" / "c").rglob("*")) or any(
        (path / "full").glob("*.nc")
    )


def wipe(path: Path) -> None:
    """Remove everything of a store but its lock (to create it again)."""
    for name in foreign_entries(path):
        _remove(path / name)


def repair_fixed(
    path: Path,
    layout: Layout,
    attrs: dict,
    draws: np.ndarray,
    overrides: Sequence[Sequence[str]],
    parts: list[str],
) -> None:
    """Put back files written when the store was created (metadata, what the plan fixes): they
    are made again from the plan in a scratch store and restored only if their hash is the one
    the manifest recorded; a StoreError otherwise."""
    import tempfile

    recorded = manifest.load(path)["fixed"]
    with tempfile.TemporaryDirectory(prefix="phalanx-rebuild-") as tmp:
        scratch = Path(tmp) / "store"
        create(scratch, layout, {k: v for k, v in attrs.items() if k != "format"}, draws,
               overrides)  # fmt: skip
        for part in parts:
            if manifest.file_state(scratch / part) != recorded.get(part):
                raise StoreError(
                    f"{str(path)!r} is damaged beyond repair: {part} cannot be made again as "
                    "it was (run the sweep again into a new --out)"
                )
        for part in parts:
            _remove(path / part)
            if (scratch / part).is_file():
                (path / part).parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(scratch / part, path / part)


def clean_partial(path: Path) -> None:
    """Remove the temporary files of writes a killed process left behind."""
    for p in path.rglob("*.partial"):
        _remove(p)


# ----------------------------------------------------------------- reading
def open_grid(path: Path) -> xr.Dataset:
    """The store as `xarray.open_zarr` gives it (dims: grid axes, sample, ...), in memory, after
    checking every file against the manifest."""
    verified(path, read_attrs(path))
    return _load(path)


def _load(path: Path) -> xr.Dataset:
    """Load array by array, so that a file the manifest cannot vouch for (one of a chunk not
    computed yet) names its array instead of ending in a decoder's traceback."""
    with xr.open_zarr(str(path), chunks=None) as ds:
        for name in ds.variables:
            try:
                ds[name].load()
            except Exception as exc:  # any decoder or file error: the store's fault, not ours
                raise StoreError(
                    f"{str(path)!r}: cannot read {name}: {type(exc).__name__}: {exc} (a chunk "
                    "not computed yet holds a damaged file? --resume writes it again)"
                ) from None
        return ds.load()


def open_runs(path: Path) -> xr.Dataset:
    """Every completed run of the store along one dim `run` (sorted), with its grid values,
    sample and cell as coordinates along `run` (in memory). Completed: listed in the manifest,
    every file of it intact (a StoreError naming the damage otherwise)."""
    attrs = read_attrs(path)
    listed = verified(path, attrs)["chunks"]
    grid = _load(path)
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
    complete = np.zeros(n, bool)
    for entry in listed.values():
        complete[int(entry["runs"][0]) : int(entry["runs"][1]) + 1] = True
    ds = ds.isel(run=complete)
    if not ds.sizes["run"]:
        raise StoreError(f"{str(path)!r} holds no completed run yet")
    return ds.sortby("run")


def bits(a) -> np.ndarray:
    """float64 array as int64 bit patterns (for exact comparisons, NaN included)."""
    return np.ascontiguousarray(np.asarray(a, np.float64)).view(np.int64)
