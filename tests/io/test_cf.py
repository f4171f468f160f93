"""result.nc as a standard file: CF conventions (cf_xarray, the CF checker), units everywhere,
compression, and the round trip through phalanx.open_result."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import phalanx as px

CF_TABLES = Path(__file__).parents[1] / "data" / "cf"  # the checker's tables, offline
T_FINAL = 2.0


@pytest.fixture(scope="module")
def ds():
    return px.simulate(px.load_scenario("paper-sine", set={"sim.t_final": T_FINAL}))


@pytest.fixture(scope="module")
def path(ds, tmp_path_factory):
    return px.save(ds, tmp_path_factory.mktemp("cf") / "result.nc")


def test_every_variable_and_coordinate_has_long_name_and_numeric_ones_units(ds, path):
    for source in (ds, xr.open_dataset(path, decode_times=False)):
        for name, var in source.variables.items():
            if name == "quantization_info":
                continue
            assert var.attrs.get("long_name"), name
            if var.dtype.kind in "fi":
                assert var.attrs.get("units"), name
    assert ds.attrs["Conventions"] == "CF-1.8"
    assert ds.attrs["featureType"] == "trajectory"


def test_one_unit_per_variable():
    """m/s and rad/s never share a variable: the channels of alpha, alpha_f, e4 are split."""
    from phalanx.io._variables import VARIABLES

    for var in VARIABLES:
        assert var.units and "," not in var.units, var.name
    names = {v.name for v in VARIABLES}
    assert {"alpha_v", "alpha_w", "alpha_f_v", "alpha_f_w", "e4_v", "e4_w"} <= names


def test_cf_xarray_finds_the_robot_axis_and_time_is_plain_seconds(path):
    """Time is stored as seconds since the start of the run (units "s"), not as a CF time axis
    with a placeholder date: the price is that CF tools do not see a T axis."""
    import cf_xarray  # noqa: F401  (registers the .cf accessor)

    plain = xr.open_dataset(path)
    assert plain.cf.cf_roles["trajectory_id"] == ["robot"]
    assert "T" not in plain.cf.axes
    assert plain.time.dtype == np.float64 and plain.time.attrs["units"] == "s"
    back = px.open_result(path)
    assert back.time.dtype == np.float64
    assert back.time.attrs["units"] == "s"


def test_plain_xarray_without_cftime_opens_the_file_and_selects_by_seconds(path):
    """As a base install has it (h5netcdf, neither netCDF4 nor cftime): select by seconds."""
    code = (
        "import sys; sys.modules['cftime'] = sys.modules['netCDF4'] = None\n"
        "import xarray as xr\n"
        f"for engine in (None, 'h5netcdf'):\n"
        f"    ds = xr.open_dataset({str(path)!r}, engine=engine)\n"
        f"    late = ds.sel(time=slice({T_FINAL / 2}, None))\n"
        f"    assert float(late.time[0]) == {T_FINAL / 2} and late.x.dims[0] == 'time'\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stdout.strip() == "ok", out.stderr


def _cf_checker() -> list[str]:
    """The cfchecks command, or a skip that CI turns into a failure (PHALANX_REQUIRE_CF_CHECKER)."""
    probe = subprocess.run(
        [sys.executable, "-c", "import cfchecker.cfchecks"], capture_output=True, text=True
    )
    if probe.returncode != 0:
        reason = (
            "the CF checker (pip cfchecker; needs libudunits2) is not usable: "
            + (probe.stderr.strip().splitlines() or ["?"])[-1]
        )
        if os.environ.get("PHALANX_REQUIRE_CF_CHECKER") == "1":
            pytest.fail(reason)
        pytest.skip(reason)
    return [sys.executable, "-m", "cfchecker.cfchecks"]


def test_the_cf_checker_finds_no_error(path):
    command = _cf_checker()
    tables = ["-s", "standard-names.xml", "-a", "area-types.xml", "-r", "region-names.xml"]
    tables = [t if t.startswith("-") else str(CF_TABLES / t) for t in tables]
    out = subprocess.run([*command, *tables, str(path)], capture_output=True, text=True)
    report = out.stdout + out.stderr
    assert "ERRORS detected: 0" in report, report
    warnings = [line for line in report.splitlines() if line.startswith("WARN:")]
    # the only warning: the string labels are not numeric coordinate variables (three of them)
    assert len(warnings) == 3, warnings
    assert all(re.match(r"WARN: \(5\): Possible incorrect declaration", w) for w in warnings)


def test_default_save_rounds_to_the_solver_tolerance_and_compresses(ds, path, tmp_path):
    lossless = px.save(ds, tmp_path / "lossless.nc", significant_bits=52)
    rounded = px.open_result(path)
    assert rounded.x.attrs["quantization_nsb"] == 27  # rtol = 1e-6 + 7 bits
    assert "quantization_info" not in rounded
    for name in ("x", "e1", "tau", "a_hat_v"):
        a, b = ds[name].values, rounded[name].values
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
        np.testing.assert_allclose(b, a, rtol=2.0**-28, atol=0)
    np.testing.assert_array_equal(px.open_result(lossless).x.values, ds.x.values)
    # a 2 s run is mostly file overhead; the 80 s paper run is 3.2 MB against 11.6 MB
    # uncompressed (docs/results.md), measured by benchmarks/bench_result_file.py
    assert path.stat().st_size < lossless.stat().st_size


def test_a_file_read_back_and_saved_again_is_unchanged(path, tmp_path):
    once = px.open_result(path)
    again = px.open_result(px.save(once, tmp_path / "again.nc"))
    xr.testing.assert_identical(again, once)
    for name in once.data_vars:
        np.testing.assert_array_equal(again[name].values, once[name].values)


def test_bad_significant_bits_is_a_phalanx_error(ds, tmp_path):
    with pytest.raises(px.ResultError, match="significant_bits"):
        px.save(ds, tmp_path / "x.nc", significant_bits=60)
