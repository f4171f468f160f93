"""What a run imports, in a process of its own: no dask (nor distributed, zarr, matplotlib) where
nothing needs them, and xarray still treats dask arrays as dask arrays once dask is imported
(`_config.defer_dask_in_xarray`)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SUITE_CACHE = Path(__file__).resolve().parents[1] / ".jax-cache"  # as tests/conftest.py

RUN = """
import json, sys
import phalanx as px
px.enable_compilation_cache()
ds = px.simulate(px.load_scenario("paper-sine", set={"sim.t_final": 0.5}))
px.save(ds, sys.argv[1])
px.open_result(sys.argv[1])
px.metrics(ds)
heavy = ("dask", "distributed", "zarr", "matplotlib")
print(json.dumps(sorted(m for m in heavy if m in sys.modules)))
"""

XARRAY = """
import json, sys
import numpy as np
import xarray as xr
from phalanx._config import defer_dask_in_xarray

defer_dask_in_xarray()
ds = xr.Dataset({"a": ("x", np.arange(4.0))}, coords={"x": np.arange(4)})
ds.to_netcdf(sys.argv[1] + "/plain.nc", engine="h5netcdf")
back = xr.open_dataset(sys.argv[1] + "/plain.nc", engine="h5netcdf").load()
before = "dask" in sys.modules

import dask.array as da

lazy = xr.Dataset({"a": ("x", da.ones(4, chunks=2))})
lazy.to_netcdf(sys.argv[1] + "/lazy.nc", engine="h5netcdf")
chunked = xr.open_dataset(sys.argv[1] + "/lazy.nc", engine="h5netcdf", chunks={})
print(json.dumps({
    "dask_before": before,
    "plain_equal": bool(back.identical(ds)),
    "chunks": [list(c) for c in lazy.a.chunks],
    "is_dask": type(lazy.a.data).__module__.startswith("dask"),
    "sum": float(lazy.a.sum().compute()),
    "reopened_chunks": chunked.a.chunks is not None,
    "reopened_values": chunked.a.values.tolist(),
}))
"""


def _python(code: str, *args: str, env: dict | None = None) -> str:
    proc = subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        timeout=900,
        env={**os.environ, **(env or {})},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout.strip().splitlines()[-1]


@pytest.mark.slow  # a fresh process that simulates
def test_a_run_imports_no_dask_zarr_or_matplotlib(tmp_path):
    env = {"PHALANX_CACHE_DIR": str(SUITE_CACHE), "EQX_ON_ERROR": "nan"}
    assert json.loads(_python(RUN, str(tmp_path / "result.nc"), env=env)) == []


@pytest.mark.slow  # a fresh process that simulates
def test_xarray_still_knows_dask_arrays_once_dask_is_imported(tmp_path):
    out = json.loads(_python(XARRAY, str(tmp_path)))
    assert out == {
        "dask_before": False,
        "plain_equal": True,
        "chunks": [[2, 2]],
        "is_dask": True,
        "sum": 4.0,
        "reopened_chunks": True,
        "reopened_values": [1.0, 1.0, 1.0, 1.0],
    }
