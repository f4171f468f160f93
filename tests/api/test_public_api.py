"""The public API is the contract: `phalanx.__all__` is pinned here, every name in it exists,
importing phalanx leaves JAX's configuration alone, and the README's snippet runs as written
in a fresh process (float64 scoped to phalanx's calls, a plug-in loaded by entry point)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import phalanx as px

from .plugin_env import plugin_env

PUBLIC = [
    "AnimationError",
    "AttackError",
    "AttackSynthesis",
    "AttackTrace",
    "BuiltScenario",
    "Calibration",
    "Comparison",
    "ControllerSignals",
    "DetectionError",
    "DetectionStudy",
    "Detector",
    "ExportError",
    "FleetError",
    "FollowerController",
    "KeyFileError",
    "Measurement",
    "MetricWarning",
    "Oracle",
    "PhalanxError",
    "Plant",
    "PlotError",
    "PluginError",
    "Problem",
    "Replay",
    "ResultError",
    "RunInterrupted",
    "SafetyFilter",
    "Scenario",
    "ScenarioError",
    "ScenarioWarning",
    "Signal",
    "SimulationError",
    "StoreError",
    "SweepError",
    "SweepPlan",
    "SweepReport",
    "SweepSummary",
    "Window",
    "__version__",
    "animate",
    "build",
    "bundled_scenarios",
    "bundled_sweeps",
    "calibrate_detector",
    "collisions",
    "compare",
    "controller_kinds",
    "detector_kinds",
    "enable_compilation_cache",
    "env",
    "evaluate_detectors",
    "export",
    "load_scenario",
    "load_sweep",
    "metrics",
    "open_result",
    "open_sweep",
    "plant_kinds",
    "plots",
    "register_controller",
    "register_detector",
    "register_plant",
    "register_safety_filter",
    "register_signal",
    "replay",
    "report",
    "run_fleet",
    "run_sweep",
    "safety_filter_kinds",
    "safety_metrics",
    "save",
    "signal_kinds",
    "sim",
    "simulate",
    "solve_chunk",
    "summarize_sweep",
    "synthesize_attack",
    "write_keys",
]


def test_all_is_pinned_and_every_name_exists():
    assert px.__all__ == PUBLIC
    for name in PUBLIC:
        assert hasattr(px, name), name
    for name in px.plots.__all__:
        assert callable(getattr(px.plots, name)), name


def test_every_error_phalanx_raises_on_purpose_is_a_phalanx_error():
    errors = [getattr(px, n) for n in PUBLIC if n.endswith("Error")]
    assert all(issubclass(e, px.PhalanxError) for e in errors)
    assert px.SimulationError.exit_code == 1
    assert {e.exit_code for e in errors if e is not px.SimulationError} == {2}


def test_bundled_scenarios_are_listed_with_descriptions():
    bundled = px.bundled_scenarios()
    assert {"paper-sine", "paper-impulse", "tree-20"} <= set(bundled)
    assert all(isinstance(d, str) and d for d in bundled.values())


def test_bundled_sweeps_are_listed_with_descriptions_and_load_by_name():
    bundled = px.bundled_sweeps()
    assert {"paper-mc", "paper-gains", "hardened-mc", "hardware-delay"} <= set(bundled)
    assert all(isinstance(d, str) and d for d in bundled.values())
    plan = px.load_sweep("paper-gains")
    assert plan.spec.name == "paper-gains" and plan.n_runs == 9


def _run(code: str) -> subprocess.CompletedProcess:
    """`code` in a fresh Python, with no JAX setting inherited from this process (the CLI's
    process defaults, which tests that invoke it set in os.environ, included)."""
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True, text=True, timeout=600, env=env,
    )  # fmt: skip


@pytest.mark.slow
def test_import_leaves_jax_global_config_alone_and_simulate_is_float64():
    out = _run(
        """
        import jax
        import phalanx as px
        assert not jax.config.jax_enable_x64
        ds = px.simulate(px.load_scenario("paper-sine", set={"sim.t_final": 0.1}))
        assert not jax.config.jax_enable_x64
        print(ds.e1.dtype, ds.tau.dtype)
        """
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split() == ["float64", "float64"]


@pytest.mark.slow
def test_solve_chunk_refuses_float32():
    out = _run(
        """
        import jax.numpy as jnp
        import phalanx as px
        built = px.build(px.load_scenario("paper-sine", set={"sim.t_final": 0.1}))
        try:
            px.solve_chunk(built.loop, built.y0, 0.0, 0.1, jnp.zeros(2), built.settings,
                           built.guards)
        except px.PhalanxError as exc:
            print("refused:", exc)
        """
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "refused:" in out.stdout and "jax.enable_x64" in out.stdout


README = Path(__file__).resolve().parents[2] / "README.md"


def readme_snippet() -> str:
    """The README's Python example, as the README shows it."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    return next(b for b in blocks if "px.compare(scn" in b)


CHECKS = """
import numpy as np
assert ds.sizes["time"] == 2001 and ds.attrs["status"] == "ok"
assert list(table.index) == [1, 2, 3, 4] and table.rms_e1.max() < 0.05
# the file keeps 27 significant bits (a relative error of at most 2**-28, docs/results.md)
assert all(np.allclose(ds[v].values, ds2[v].values, rtol=2.0**-27, atol=0, equal_nan=True)
           for v in ds.data_vars)
assert len(ax.lines) == 8  # e1 and e2 of four followers on one Axes
assert list(cmp.results) == ["secure", "dsc-rbfn", "my-pd"]
assert set(cmp.frame.controller) == {"secure", "dsc-rbfn", "my-pd"}
try:
    scn.replace({"controller.k1": -1})
except px.ScenarioError as exc:
    assert "controller.k1" in str(exc)
else:
    raise AssertionError("a negative gain was accepted")
print("snippet ok")
"""


@pytest.mark.slow
def test_readme_snippet_runs_as_written(tmp_path):
    """The README's snippet as the README shows it, in a fresh process with the example plug-in
    installed (by its entry-point metadata), then checks on what it produced."""
    env = {**plugin_env(tmp_path), "MPLBACKEND": "Agg"}
    out = subprocess.run(
        [sys.executable, "-c", readme_snippet() + CHECKS],
        capture_output=True, text=True, timeout=900, cwd=tmp_path, env=env,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-4000:]
    assert "snippet ok" in out.stdout
