"""`plant = "mujoco"` from the command line: `phalanx run`, `compare` and `animate --renderer
mujoco` work, and bad MuJoCo keys or a missing OpenGL backend give one line and exit 2."""

from __future__ import annotations

import ctypes.util
import os
import subprocess
import sys
from pathlib import Path

import pytest
import xarray as xr

pytest.importorskip("mujoco", reason="the mujoco plant's tests need pip install -e '.[mujoco]'")

SHORT = ["--set", "sim.t_final=0.5", "--set", "sim.control_rate=100", "--set", "plant.kind=mujoco"]


def phalanx(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).parent / "phalanx"
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=600,
                          env={**os.environ, **(env or {})})  # fmt: skip


@pytest.fixture(scope="module")
def mujoco_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("mj") / "run"
    done = phalanx("run", "paper-sine", *SHORT, "--set", "plant.friction=5", "--out", str(out),
                   "--no-figures", "-q")  # fmt: skip
    assert done.returncode == 0, done.stderr
    return out


def test_phalanx_run_on_mujoco_says_what_stepped_the_bodies(mujoco_run):
    ds = xr.open_dataset(mujoco_run / "result.nc", engine="h5netcdf")
    assert "MujocoUnicycle on the host" in ds.attrs["solver"]
    assert ds.sizes["time"] == 51
    assert 'kind = "mujoco"' in (mujoco_run / "scenario.toml").read_text()


MUJOCO = ["--set", "plant.kind=mujoco", "--set", "sim.t_final=0.5"]


@pytest.mark.parametrize(
    ("sets", "key"),
    [
        (["--set", "sim.control_rate=100", "--set", "plant.friction=-1"], "plant.friction"),
        (["--set", "sim.control_rate=200", "--set", "plant.timestep=0.008"], "plant.timestep"),
        (["--set", "sim.control_rate=100", "--set", "plant.integrator=verlet"], "plant.integrator"),
        ([], "sim.control_rate"),  # a body stepped by MuJoCo needs sampled-data control
    ],
)
def test_bad_mujoco_keys_are_one_line_and_exit_2(tmp_path, sets, key):
    done = phalanx("run", "paper-sine", *MUJOCO, *sets, "--out", str(tmp_path / "x"), "-q")
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and "Traceback" not in done.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_compare_runs_on_mujoco(tmp_path):
    done = phalanx("compare", "paper-sine", *SHORT, "--set", "plant.friction=5",
                   "--controllers", "secure,kinematic", "--out", str(tmp_path / "cmp"), "-q",
                   "--no-figures")  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "cmp" / "metrics.csv").exists()


def test_animate_renders_the_mujoco_bodies(mujoco_run, tmp_path):
    gif = tmp_path / "mj.gif"
    done = phalanx("animate", str(mujoco_run / "result.nc"), "--out", str(gif), "--renderer",
                   "mujoco", "--every", "25", "-q")  # fmt: skip
    if "OpenGL backend" in done.stderr and not os.environ.get("PHALANX_REQUIRE_GL"):
        pytest.skip(done.stderr.strip())  # CI installs EGL and sets PHALANX_REQUIRE_GL
    assert done.returncode == 0, done.stderr
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 3 and im.size == (640, 480)
        assert len(im.convert("RGB").getcolors(1 << 16) or []) > 8  # not a blank frame


@pytest.mark.skipif(ctypes.util.find_library("OSMesa") is not None, reason="OSMesa is installed")
def test_animate_without_an_opengl_backend_is_one_line_naming_what_to_install(mujoco_run, tmp_path):
    """MUJOCO_GL=osmesa on a machine without the OSMesa library: the renderer cannot start."""
    done = phalanx("animate", str(mujoco_run / "result.nc"), "--out", str(tmp_path / "a.gif"),
                   "--renderer", "mujoco", "-q", env={"MUJOCO_GL": "osmesa"})  # fmt: skip
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "libegl1" in lines[0] and "libosmesa6" in lines[0]
    assert not (tmp_path / "a.gif").exists()


@pytest.mark.slow
def test_a_sweep_over_the_floor_friction_runs_on_mujoco(tmp_path):
    """A sweep's runs of a MuJoCo scenario go through the host loop on the dask workers."""
    spec = tmp_path / "friction.toml"
    spec.write_text(
        'name = "friction"\nbase = "paper-sine"\n'
        'set = ["sim.control_rate=100", "plant.kind=\\"mujoco\\"", "sim.t_final=0.3"]\n'
        "samples = 1\nseed = 0\nmetrics_t_start = 0.0\n"
        '[grid]\n"plant.friction" = [5.0, 0.3]\n'
    )
    done = phalanx("sweep", str(spec), "--out", str(tmp_path / "sw"), "--workers", "1", "-q")
    assert done.returncode == 0, done.stderr
    import phalanx as px

    runs = px.open_sweep(tmp_path / "sw")
    assert sorted(runs["friction"].values.tolist()) == [0.3, 5.0]
    assert bool(runs.rms_e1.notnull().all())
