"""Result Dataset layout and the NetCDF round trip (phalanx.results), on a very short run."""

from __future__ import annotations

import re
import tomllib

import numpy as np
import pytest
import xarray as xr

import phalanx
from phalanx.io._results import load, save, to_dataset
from phalanx.scenario._build import build
from phalanx.scenario._load import load_scenario, validate_scenario
from phalanx.sim._simulate import integrate

# The same short horizon as tests/sim/test_failures.py and tests/test_cli.py: one compiled program.
T_FINAL = 0.5
N_SAMPLES = 51  # 100 Hz over [0, 0.5]
ROBOTS = [0, 1, 2, 3, 4]
FOLLOWERS = [1, 2, 3, 4]
KINEMATIC = ("x", "y", "theta", "v", "omega")  # defined for every robot, the root included


@pytest.fixture(scope="module")
def run():
    built = build(load_scenario("paper-sine", [f"sim.t_final={T_FINAL}"]))
    traj = integrate(
        built.loop, built.y0, built.t_final, built.sample_rate, built.settings, built.guards
    )
    assert traj.failure is None
    return built, traj


@pytest.fixture(scope="module")
def ds(run):
    return to_dataset(*run)


@pytest.fixture(scope="module")
def saved(ds, tmp_path_factory):
    """Saved with every bit kept (the default rounds, see test_quantize.py)."""
    path = save(ds, tmp_path_factory.mktemp("result") / "result.nc", significant_bits=52)
    return path, load(path)


def test_dims_and_coords(ds):
    assert dict(ds.sizes) == {"time": N_SAMPLES, "robot": 5, "wheel": 2, "channel": 2, "field": 3}
    assert ds.robot.values.tolist() == ROBOTS
    assert ds.wheel.values.tolist() == ["right", "left"]
    assert ds.channel.values.tolist() == ["linear", "angular"]
    assert ds.field.values.tolist() == ["theta", "v", "omega"]
    assert ds.time.attrs["units"] == "s"
    for name in (*KINEMATIC, "l", "e1", "e2", "a_hat_v", "attack_v", "received_w"):
        assert ds[name].dims == ("time", "robot"), name
    for name in ("tau", "tau_d"):
        assert ds[name].dims == ("time", "robot", "wheel"), name
    for name in ("alpha_v", "alpha_w", "alpha_f_v", "alpha_f_w", "e4_v", "e4_w"):
        assert ds[name].dims == ("time", "robot"), name
    for name in ("rbf_out", "W_norm"):
        assert ds[name].dims == ("time", "robot", "channel"), name
    assert ds.leader.dims == ("robot",)
    assert ds.sensor_offset.dims == ("robot",)


def test_time_axis_is_the_100_hz_grid(ds):
    t = ds.time.values
    np.testing.assert_array_equal(t, np.arange(N_SAMPLES) / 100.0)
    assert t[0] == 0.0
    assert t[-1] == T_FINAL


def test_values_are_float64_and_followers_finite(ds):
    for name, var in ds.data_vars.items():
        if name == "leader":
            continue
        assert var.dtype == np.float64, name
        values = var.sel(robot=FOLLOWERS).values
        assert np.all(np.isfinite(values)), name
    for name in KINEMATIC:
        assert np.all(np.isfinite(ds[name].values)), name


def test_root_leader_has_nan_follower_only_variables(ds):
    follower_only = [n for n, v in ds.data_vars.items() if "time" in v.dims and n not in KINEMATIC]
    assert {"l", "e1", "e2", "e3", "tau", "alpha_v", "W_norm", "a_hat_v"} <= set(follower_only)
    for name in follower_only:
        assert np.all(np.isnan(ds[name].sel(robot=0).values)), name
    assert int(ds.leader.sel(robot=0)) == -1
    assert np.isnan(float(ds.sensor_offset.sel(robot=0)))
    assert ds.leader.sel(robot=FOLLOWERS).values.tolist() == [0, 0, 1, 2]
    np.testing.assert_array_equal(ds.sensor_offset.sel(robot=FOLLOWERS).values, 0.3)


def test_dataset_holds_the_trajectory(run, ds):
    _, traj = run
    rec = traj.record
    np.testing.assert_array_equal(ds.time.values, traj.ts)
    np.testing.assert_array_equal(ds.x.values, rec.pose[:, :, 0])
    np.testing.assert_array_equal(ds.theta.values, rec.pose[:, :, 2])
    np.testing.assert_array_equal(ds.omega.values, rec.velocity[:, :, 1])
    np.testing.assert_array_equal(ds.e1.sel(robot=FOLLOWERS).values, rec.e1)
    np.testing.assert_array_equal(ds.tau.sel(robot=FOLLOWERS).values, rec.tau)
    np.testing.assert_array_equal(
        ds.a_hat_w.sel(robot=FOLLOWERS).values, rec.controller.a_hat[..., 1]
    )
    np.testing.assert_array_equal(ds.attack_v.sel(robot=FOLLOWERS).values, rec.attack[..., 1])
    # the leader starts at the scenario pose, the errors are l - l_d
    assert ds.x.sel(robot=0).values[0] == 0.0
    assert ds.theta.sel(robot=0).values[0] == pytest.approx(np.pi / 4)
    np.testing.assert_allclose(ds.e1.values, ds.l.values - ds.l_d.values, atol=1e-12)
    np.testing.assert_array_equal(ds.l_d.sel(robot=FOLLOWERS).values, 3.0)


def test_attrs(run, ds):
    _, traj = run
    a = ds.attrs
    assert a["status"] == "ok"
    assert a["failure"] == ""
    assert a["scenario_name"] == "paper-sine"
    assert a["phalanx_version"] == phalanx.__version__
    assert re.fullmatch(r"[0-9a-f]{40}(-dirty)?|unknown", a["git_commit"]), a["git_commit"]
    assert a["t_final"] == T_FINAL
    assert a["solver"] == "tsit5"
    assert a["num_steps"] == traj.num_steps > 0
    assert a["num_rejected_steps"] == traj.num_rejected
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00", a["created"])


def test_git_commit_is_found_in_this_checkout(ds):
    assert ds.attrs["git_commit"] != "unknown"  # the tests run from the repository


def test_scenario_attr_reloads_to_the_same_scenario(run, saved):
    built, _ = run
    _, back = saved
    scn = validate_scenario(tomllib.loads(back.attrs["scenario"]), "attr")
    assert scn == built.scenario
    assert scn.sim.t_final == T_FINAL


def test_save_then_load_is_identical(ds, saved):
    path, back = saved
    assert path.name == "result.nc"
    assert path.is_file()
    assert not path.with_name("result.nc.partial").exists()
    xr.testing.assert_identical(back, ds)
    for name, var in ds.variables.items():
        assert back[name].dtype == var.dtype, name
        np.testing.assert_array_equal(back[name].values, var.values)  # NaN == NaN here
    assert back.attrs.keys() == ds.attrs.keys()
    for key, value in ds.attrs.items():
        assert back.attrs[key] == value, key


def test_load_closes_the_file(saved, tmp_path):
    path, _ = saved
    copy = tmp_path / "copy.nc"
    copy.write_bytes(path.read_bytes())
    load(copy)
    copy.unlink()  # no open handle keeps it alive (and on Windows this would fail)
    assert not copy.exists()


def test_save_overwrites_an_existing_result(ds, tmp_path):
    path = tmp_path / "result.nc"
    path.write_bytes(b"old")
    save(ds, path, significant_bits=52)
    xr.testing.assert_identical(load(path), ds)


def test_save_works_inside_a_dask_worker(tmp_path):
    """xarray guards a write with a distributed lock when a client is the default; for the
    in-memory file save builds, no scheduler knows that lock (it failed inside sweeps)."""
    distributed = pytest.importorskip("distributed")
    ds = xr.Dataset({"x": ("time", np.arange(3.0))}, coords={"time": np.arange(3.0)})
    with distributed.Client(n_workers=1, threads_per_worker=1, dashboard_address=None) as client:
        path = client.submit(phalanx.save, ds, tmp_path / "r.nc").result()
    assert xr.open_dataset(path, engine="h5netcdf")["x"].values.tolist() == [0.0, 1.0, 2.0]
