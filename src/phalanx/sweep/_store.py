"""The sweep store: one Zarr (v3) store per sweep, written chunk by chunk, safe to kill.

Layout of `OUT/` (a Zarr group; docs/sweeps.md):

    zarr.json            root group; attrs: sweep file text, fingerprint, seed, phalanx version,
                         git commit, dependency versions, runs, chunk size, batch width, ...
    chunks/c000012/      one Zarr group per completed chunk (xarray dataset, dim `run`)
    full/run-000003.nc   full time series of the runs that keep them (result.nc layout)
    .partial/            chunks being written; never read, removed on resume

A chunk is written under `.partial/` and renamed into `chunks/` only once it is complete
(`os.rename` of a folder is atomic on one file system), so a reader that concatenates
`chunks/*` sees every completed chunk exactly once and never a partial one, whenever the writer
was killed. Chunk ids are fixed by the plan (run r is in chunk r // chunk_size), so a resumed
sweep computes exactly the missing chunks.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from importlib import metadata
from pathlib import Path

import numpy as np
import xarray as xr
import zarr

from .._errors import StoreError

FORMAT = "phalanx-sweep/1"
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


def chunk_name(chunk: int) -> str:
    return f"c{chunk:06d}"


def is_store(path: Path) -> bool:
    return (path / "zarr.json").is_file() and (path / "chunks").is_dir()


def read_attrs(path: Path) -> dict:
    if not is_store(path):
        raise StoreError(f"{str(path)!r} is not a phalanx sweep store (no zarr.json / chunks/)")
    attrs = dict(zarr.open_group(str(path), mode="r").attrs)
    if attrs.get("format") != FORMAT:
        raise StoreError(
            f"{str(path)!r} is not a phalanx sweep store (format {attrs.get('format')!r})"
        )
    return attrs


def create(path: Path, attrs: dict) -> None:
    """A new, empty store (the folder must not hold one already)."""
    path.mkdir(parents=True, exist_ok=True)
    zarr.open_group(str(path), mode="w", attributes={"format": FORMAT, **attrs})
    (path / "chunks").mkdir()
    (path / "full").mkdir(exist_ok=True)


def completed_chunks(path: Path) -> set[int]:
    done = set()
    for p in (path / "chunks").iterdir():
        if p.name.startswith("c") and (p / "zarr.json").is_file():
            done.add(int(p.name[1:]))
    return done


def clean_partial(path: Path) -> None:
    shutil.rmtree(path / ".partial", ignore_errors=True)


def write_chunk(path: Path, chunk: int, ds: xr.Dataset, full: dict[int, xr.Dataset]) -> None:
    """Write one chunk atomically: first its full series, then the chunk group by a rename."""
    from ..io._results import save

    for run, fds in full.items():
        save(fds, path / "full" / f"run-{run:06d}.nc")  # itself written to a temp name + rename
    tmp_root = path / ".partial"
    tmp_root.mkdir(exist_ok=True)
    tmp = tmp_root / f"{chunk_name(chunk)}-{uuid.uuid4().hex[:8]}"
    encoded = ds.copy()
    for name in ("status", "error", "overrides"):
        encoded[name] = encoded[name].astype(object)
    encoded.to_zarr(str(tmp), mode="w", consolidated=False, zarr_format=3)
    final = path / "chunks" / chunk_name(chunk)
    if final.exists():  # another writer finished it first: keep that one
        shutil.rmtree(tmp)
        return
    os.rename(tmp, final)


def open_runs(path: Path) -> xr.Dataset:
    """Every completed run of the store, sorted by run index (in memory)."""
    read_attrs(path)
    parts = []
    for chunk in sorted(completed_chunks(path)):
        with xr.open_zarr(str(path / "chunks" / chunk_name(chunk)), consolidated=False) as d:
            parts.append(d.load())
    if not parts:
        raise StoreError(f"{str(path)!r} holds no completed chunk yet")
    ds = xr.concat(parts, dim="run", data_vars="all", coords="minimal", join="outer")
    ds = ds.sortby("run")
    for name in ("status", "error", "overrides"):
        ds[name] = (ds[name].dims, np.array([str(x) for x in ds[name].values], dtype=str))
    return ds


def attrs_json(value) -> str:
    return json.dumps(value, sort_keys=True)


def bits(a) -> np.ndarray:
    """float64 array as int64 bit patterns (for exact comparisons, NaN included)."""
    return np.ascontiguousarray(np.asarray(a, np.float64)).view(np.int64)
