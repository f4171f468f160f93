"""Tiny results shared by the report tests, made once per session: a 2-controller comparison of
paper-sine over 6 s (its secure run is the run fixture), a run that really fails, and a real
4-run sweep store over 3 s. Small enough that every report test together stays under 2 min."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

import phalanx as px

SWEEP = """
name = "tiny"
base = "paper-sine"
set = ["sim.t_final=3", "sim.sample_rate=20"]
samples = 2
seed = 1
chunk_size = 2
metrics_t_start = 1.0
metrics = ["rms_e1", "rms_e2", "peak_tau"]

[grid]
"controller.k1" = [5.0, 10.0]

[random]
"robots[*].params.m_b" = { dist = "relative", p = 0.2 }

[traces]
vars = ["e1", "e2"]
rate = 4.0
"""


@pytest.fixture(scope="session")
def compare_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("compare")
    scn = px.load_scenario("paper-sine", set={"sim.t_final": 6})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", px.MetricWarning)  # kinematic never settles in 6 s
        px.compare(scn, controllers=["secure", "kinematic"], out=out)
    return out


@pytest.fixture(scope="session")
def run_nc(compare_dir) -> Path:
    return compare_dir / "secure" / "result.nc"


@pytest.fixture(scope="session")
def failed_nc(tmp_path_factory) -> Path:
    """A run stopped by a guard (as in docs/python.md): its samples up to the failure."""
    crash = px.load_scenario(
        "paper-sine", set={"sim.t_final": 6, "formation.l_d": 0.2, "sim.min_distance": 0.3}
    )
    with pytest.raises(px.SimulationError) as info:
        px.simulate(crash)
    return px.save(info.value.dataset, tmp_path_factory.mktemp("failed") / "result.nc")


@pytest.fixture(scope="session")
def sweep_store(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("sweep")
    (folder / "tiny.toml").write_text(SWEEP)
    store = folder / "tiny.zarr"
    px.run_sweep(px.load_sweep(folder / "tiny.toml"), store, workers=0)
    return store


@pytest.fixture(scope="session")
def reports(tmp_path_factory, run_nc, failed_nc, compare_dir, sweep_store) -> dict[str, Path]:
    """Each report kind written once, through the library (the CLI is tested on its own)."""
    from phalanx.reports import report

    out = tmp_path_factory.mktemp("reports")
    return {
        "run": report(run_nc, out / "run.html"),
        "failed": report(failed_nc, out / "failed.html"),
        "compare": report(compare_dir, out / "compare.html"),
        "sweep": report(sweep_store, out / "sweep.html"),
    }
