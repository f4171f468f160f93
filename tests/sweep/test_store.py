"""The store as plain xarray reads it: grid axes are dimensions with numeric coordinates, draws
are numbers, runs not computed yet say so; chunks are complete or absent; old stores are
refused with a reason. Made-up results (tests/sweep/_synthetic.py), no simulation."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import xarray as xr
import zarr

from phalanx._errors import StoreError
from phalanx.sweep import _store as store
from phalanx.sweep._spec import grid_coordinate, grid_dim_names
from phalanx.sweep._summary import open_sweep

from ._synthetic import fake_chunk, make_store


def test_plain_xarray_opens_the_store_with_grid_axes_as_coordinates(tmp_path):
    out, plan = make_store(tmp_path, samples=4)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no consolidated-metadata or unknown-object warnings
        ds = xr.open_zarr(out).load()
    assert dict(ds.sizes) == {"k1": 3, "gamma_v": 2, "sample": 4, "input": 5, "override": 7,
                              "follower": 4, "trace_time": 3}  # fmt: skip
    assert ds.k1.dtype == np.float64 and list(ds.k1.values) == [2.0, 5.0, 10.0]
    assert ds.k1.attrs["sweep_key"] == "controller.k1"
    cell = ds.sel(k1=10, gamma_v=25.0)  # a grid axis selects by value
    assert list(cell.run.values) == [20, 21, 22, 23]  # run = cell * samples + sample
    assert (cell.status.values == "ok").all()
    flat = open_sweep(out)
    np.testing.assert_array_equal(cell.rms_e1.values, flat.rms_e1.sel(run=[20, 21, 22, 23]).values)
    assert ds.rms_e1.attrs["units"] == "m" and ds.settle_e1.attrs["units"] == "s"
    # the draws are numbers over (grid, sample, input), equal to what the run was given
    assert ds.draw.dtype == np.float64
    m_b = ds.draw.sel(k1=5, gamma_v=1.0, sample=2, input="robots[1].params.m_b").item()
    run = int(ds.run.sel(k1=5, gamma_v=1.0, sample=2))
    assert m_b == plan.draws(run)[0]
    assert f"robots[1].params.m_b={m_b!r}" in list(
        ds.overrides.sel(k1=5, gamma_v=1.0, sample=2).values
    )
    # the flat view keeps the grid values along run, for selections without the grid
    assert list(flat.k1.sel(run=[0, 8, 16]).values) == [2.0, 5.0, 10.0]
    assert flat.attrs["grid_dims"] == ["k1", "gamma_v"]


def test_runs_not_computed_yet_are_pending_and_left_out(tmp_path):
    out, plan = make_store(tmp_path, samples=3, chunks=[0, 3])  # cell 0, samples 0-1; cell 1, 2
    assert plan.chunks_per_cell == 2 and [list(plan.chunk_runs(c)) for c in (0, 1, 3)] == [
        [0, 1], [2], [5]
    ]  # fmt: skip
    ds = xr.open_zarr(out)
    status = ds.status.values.reshape(-1)
    assert list(status[:6]) == ["ok", "ok", "pending", "pending", "pending", "ok"]
    assert np.isnan(ds.rms_e1.values.reshape(6 * 3, 4)[2:5]).all()
    assert (ds.num_steps.values.reshape(-1)[2:5] == -1).all()
    assert store.completed_chunks(out, plan.chunks_per_cell) == {0, 3}
    assert list(open_sweep(out).run.values) == [0, 1, 5]


def test_a_chunk_without_its_status_is_not_complete(tmp_path):
    """A writer killed after a chunk's results but before its status: the chunk is missing."""
    out, plan = make_store(tmp_path, samples=2, chunks=[])
    chunk = fake_chunk(plan, 1, 3)
    group = zarr.open_group(str(out), mode="r+")
    region = store.chunk_region(group["status"].shape, chunk.run.values)
    group["rms_e1"][region] = chunk.rms_e1.values[None, None]  # everything but the status
    assert store.completed_chunks(out, plan.chunks_per_cell) == set()
    with pytest.raises(StoreError, match="holds no completed run yet"):
        open_sweep(out)
    store.write_chunk(out, chunk, {})
    assert store.completed_chunks(out, plan.chunks_per_cell) == {1}


def test_a_store_of_the_old_layout_is_refused_with_the_reason(tmp_path):
    old = tmp_path / "old"
    (old / "chunks").mkdir(parents=True)
    attrs = {"format": "phalanx-sweep/1", "grid_keys": "[]"}
    (old / "zarr.json").write_text(
        json.dumps({"zarr_format": 3, "node_type": "group", "attributes": attrs})
    )
    with pytest.raises(StoreError, match=r"older phalanx.*phalanx-sweep/1.*new --out"):
        open_sweep(old)
    with pytest.raises(StoreError, match="not a phalanx sweep store"):
        open_sweep(tmp_path)


def test_grid_axis_names_are_short_and_unique():
    assert grid_dim_names(["controller.k1", "controller.gamma_v"]) == ("k1", "gamma_v")
    assert grid_dim_names(["robots[1].params.d1", "robots[2].params.d1", "sim.t_final"]) == (
        "robots1_params_d1", "robots2_params_d1", "t_final"
    )  # fmt: skip
    assert grid_dim_names(["controller", "plant"]) == ("controller", "plant")
    # the store's own names and metric names are taken
    assert grid_dim_names(["a.sample", "b.rms_e1"]) == ("a_sample", "b_rms_e1")
    assert grid_dim_names(["robots[4].params"]) == ("params",)


def test_grid_coordinates_are_numbers_where_the_values_are():
    assert grid_coordinate([2, 5, 10]).dtype == np.int64
    assert grid_coordinate([2, 5.5]).dtype == np.float64
    assert grid_coordinate([True, False]).dtype == bool
    labels = grid_coordinate([{"kind": "secure"}, {"kind": "dsc-rbfn", "k1": 2}, [0.0, 1.0]])
    assert list(labels) == ["secure", '{ kind = "dsc-rbfn", k1 = 2 }', "[0.0, 1.0]"]
    assert list(grid_coordinate(["secure", "my-pd"])) == ["secure", "my-pd"]


def test_the_manifest_lists_each_chunk_with_the_hash_of_its_files(tmp_path):
    """A chunk is complete when the manifest lists it; every damage is named with its chunk."""
    from phalanx.sweep import _manifest

    out, _ = make_store(tmp_path, samples=3, chunks=[0, 3])
    listed = _manifest.load(out)["chunks"]
    assert set(listed) == {"0", "3"} and listed["3"]["runs"] == [5, 5]
    assert listed["0"]["files"]["error/c/0/0/0"] is None  # all fill value: Zarr keeps no file
    assert store.damage(out) == []
    (out / "rms_e1" / "c" / "0" / "0" / "0" / "0").unlink()
    (out / "run" / "c" / "0" / "0" / "0").write_bytes(b"garbage")
    found = [str(d) for d in store.damage(out)]
    assert found == [
        "run/c/0/0/0 is damaged (its checksum differs from the manifest's)",
        "chunk 0 (runs 0..1): rms_e1/c/0/0/0/0 is missing",
    ]
    with pytest.raises(StoreError, match=r"is damaged: run/c/0/0/0 .*\(and 1 more damaged"):
        open_sweep(out)
    store.forget_chunks(out, {0})
    assert store.completed_chunks(out) == {3}


def test_files_of_the_plan_are_remade_with_the_recorded_hash(tmp_path):
    from phalanx.sweep._runner import _fixed_by_plan, layout_of

    from ._synthetic import FOLLOWERS

    out, plan = make_store(tmp_path, samples=2)
    attrs = store.read_attrs(out)
    layout = layout_of(plan, FOLLOWERS, tuple(plan.spec.metrics or ()))
    for part in ("run/c/1/0/0", "draw/zarr.json"):
        (out / part).write_bytes(b"{}")
    parts = [d.part for d in store.damage(out)]
    assert parts == ["draw/zarr.json", "run/c/1/0/0"]
    store.repair_fixed(out, layout, attrs, *_fixed_by_plan(plan), parts)
    assert store.damage(out) == []
    assert list(open_sweep(out).run.values) == list(range(plan.n_runs))
    edited = json.loads((out / "zarr.json").read_text())  # an attribute changed by hand
    edited["attributes"]["name"] = "other"
    (out / "zarr.json").write_text(json.dumps(edited))
    with pytest.raises(StoreError, match=r"beyond repair: zarr\.json cannot be made again"):
        store.repair_fixed(out, layout, store.read_attrs(out), *_fixed_by_plan(plan), ["zarr.json"])


def test_an_interrupted_creation_is_created_again_but_a_lost_manifest_is_refused(tmp_path):
    from phalanx.sweep._runner import _interrupted_creation

    out, _ = make_store(tmp_path, samples=2, chunks=[])
    (out / "manifest.json").unlink()
    assert store.completed_chunks(out) == set()
    assert _interrupted_creation(out)  # nothing computed: safe to start again
    (tmp_path / "b").mkdir()
    out, _ = make_store(tmp_path / "b", samples=2, chunks=[1])
    (out / "manifest.json").unlink()
    with pytest.raises(StoreError, match=r"manifest\.json is missing, so none of its computed"):
        _interrupted_creation(out)
    with pytest.raises(StoreError, match=r"manifest\.json is missing"):
        open_sweep(out)
