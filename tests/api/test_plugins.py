"""Your own controller, plant and signal: registered kinds validate, build and run exactly like
phalanx's own, and an installed plug-in (the example package, found by its entry point) runs
through `phalanx compare` and a dask sweep."""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib
from typing import ClassVar, Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pydantic
import pytest

import phalanx as px

from .plugin_env import EXAMPLE, plugin_env

sys.path.insert(0, str(EXAMPLE / "src"))
from phalanx_pd import PDController, PDOptions

KIND = "inline-pd"  # the example's controller registered under a name of this test's own
SHORT = {"sim.t_final": 2.0, "sim.sample_rate": 20.0}


class Square(px.Signal):
    """amplitude for the first half of each period (from t = 0), -amplitude for the second."""

    amplitude: jnp.ndarray
    period: jnp.ndarray
    start: jnp.ndarray
    end: jnp.ndarray

    def active_value(self, t):
        phase = jnp.mod(t, self.period) / self.period
        return jnp.where(phase < 0.5, self.amplitude, -self.amplitude)

    def breakpoints(self):
        return []  # (a real square wave would list its edges; see the test below)


class SquareOptions(pydantic.BaseModel):
    amplitude: float
    period: float = pydantic.Field(gt=0)


class LagState(eqx.Module):
    pose: jnp.ndarray
    velocity: jnp.ndarray


class Lagged(px.Plant):
    """A kinematic unicycle whose velocity follows the command with a first-order lag."""

    input: ClassVar[Literal["torque", "velocity"]] = "velocity"
    lag: jnp.ndarray

    def initial_state(self, pose, velocity):
        return LagState(pose, velocity)

    def pose(self, state):
        return state.pose

    def velocity(self, state, command):
        return state.velocity

    def rates(self, state, command, disturbance):
        v, w = state.velocity[0], state.velocity[1]
        th = state.pose[2]
        return LagState(
            jnp.stack([v * jnp.cos(th), v * jnp.sin(th), w]), (command - state.velocity) / self.lag
        )


class LagOptions(pydantic.BaseModel):
    lag: float = pydantic.Field(0.05, gt=0)


@pytest.fixture(scope="module", autouse=True)
def registered():
    if KIND not in px.controller_kinds():
        px.register_controller(KIND, PDController, PDOptions)
        px.register_signal("square-test", Square, SquareOptions)
        px.register_plant("lagged-test", Lagged, LagOptions)


def test_registered_kinds_are_listed():
    assert KIND in px.controller_kinds()
    assert "square-test" in px.signal_kinds() and "lagged-test" in px.plant_kinds()
    assert {"torque", "kinematic"} <= set(px.plant_kinds())


@pytest.mark.parametrize(
    ("changes", "path", "fragment"),
    [
        ({"controller": {"kind": KIND, "kpp": 3}}, "controller.kpp", "did you mean 'kp'"),
        ({"controller": {"kind": KIND, "kp": -1}}, "controller.kp", "greater than 0"),
        ({"controller": {"kind": KIND, "kp": "fast"}}, "controller.kp", "valid number"),
        ({"controller": {"kind": "inline-pdd"}}, "controller", "did you mean 'inline-pd'"),
        ({"robots[2].controller": {"kind": KIND, "kd": 0}}, "robots[2].controller.kd",
         "greater than 0"),
        ({"attacks[0].signal": {"kind": "square-test", "amplitude": 1}},
         "attacks[0].signal.period", "missing"),
        ({"robots[1].plant": {"kind": "lagged-test", "lagg": 1}}, "robots[1].plant.lagg",
         "did you mean 'lag'"),
    ],
)  # fmt: skip
def test_registered_kinds_validate_like_phalanx_own(changes, path, fragment):
    with pytest.raises(px.ScenarioError) as info:
        px.load_scenario("paper-sine", set=changes)
    problems = info.value.problems
    assert any(p.path == path and fragment in p.message for p in problems), info.value.render()


def test_a_torque_only_controller_cannot_drive_a_velocity_plant():
    with pytest.raises(px.ScenarioError) as info:
        px.load_scenario("paper-sine", set={"controller": {"kind": KIND}, "plant": "kinematic"})
    assert any(
        p.path == "robots[1].plant" and "gives torques only" in p.message
        for p in info.value.problems
    )


@pytest.mark.parametrize(
    ("call", "fragment"),
    [
        (lambda: px.register_controller(KIND, PDController, PDOptions), "already registered"),
        (lambda: px.register_controller("Bad Name", PDController, PDOptions), "lowercase"),
        (lambda: px.register_controller("pd2", dict, PDOptions), "FollowerController"),
        (lambda: px.register_controller("pd3", PDController, dict), "pydantic model"),
        (lambda: px.register_plant("lag2", PDController, LagOptions), "Plant"),
        (lambda: px.register_signal("sq2", Lagged, SquareOptions), "Signal"),
    ],
)
def test_bad_registrations_are_plugin_errors(call, fragment):
    with pytest.raises(px.PluginError, match=fragment):
        call()


def test_options_that_declare_another_kind_are_refused():
    class Clash(pydantic.BaseModel):
        kind: Literal["other"] = "other"

    with pytest.raises(px.PluginError, match="Literal"):
        px.register_controller("clash", PDController, Clash)


@pytest.fixture(scope="module")
def mixed_run():
    """One run with every registered kind: robot 1 on the plug-in controller, robot 2 on the
    lagged plant, a square-wave attack on robot 0's v."""
    scn = px.load_scenario(
        "paper-sine",
        set={
            **SHORT,
            "robots[1].controller": {"kind": KIND, "kp": 4.0},
            "robots[2].plant": {"kind": "lagged-test", "lag": 0.1},
            "attacks[0].signal": {"kind": "square-test", "amplitude": 0.5, "period": 0.5},
        },
    )
    return scn, px.simulate(scn)


@pytest.mark.slow
def test_registered_kinds_build_and_run(mixed_run):
    scn, ds = mixed_run
    assert scn.controller_for(1).kind == KIND and scn.controller_for(1).kp == 4.0
    built = px.build(scn)
    assert {type(g.controller).__name__ for g in built.loop.controllers} == {
        "PDController", "SecureController"}  # fmt: skip
    assert {type(g.plant).__name__ for g in built.loop.plants} == {"Lagged", "TorqueUnicycle"}
    assert ds.attrs["status"] == "ok"
    assert np.isfinite(ds.tau.sel(robot=1).values).all()  # the plug-in's torques
    assert np.isnan(ds.tau.sel(robot=2).values).all()  # a velocity plant takes no torque
    a = ds.attack_v.sel(robot=1).values
    assert set(np.round(a, 12)) == {0.5, -0.5}  # the square wave, on robot 0's links


@pytest.mark.slow
def test_registered_signal_round_trips_through_the_resolved_scenario(mixed_run):
    scn, _ = mixed_run
    again = px.load_scenario(tomllib.loads(scn.to_toml()))
    assert again.attacks[0].signal.kind == "square-test"
    assert math.isclose(again.attacks[0].signal.period, 0.5)


def test_controller_kind_switch_restarts_from_the_kind_defaults():
    scn = px.load_scenario("paper-sine", set=["controller.k1=7", f'controller.kind="{KIND}"'])
    assert scn.controller.kind == KIND and scn.controller.kp == PDOptions().kp


@pytest.mark.slow
def test_installed_plugin_runs_through_compare_and_a_dask_sweep(tmp_path):
    env = plugin_env(tmp_path)
    compare = subprocess.run(
        [sys.executable, "-m", "phalanx", "compare", "paper-sine", "--controllers",
         "secure,my-pd", "--set", "sim.t_final=12", "--set", "sim.sample_rate=10",
         "--no-figures", "-q", "--out", str(tmp_path / "cmp")],
        capture_output=True, text=True, timeout=900, env=env,
    )  # fmt: skip
    assert compare.returncode == 0, compare.stderr[-3000:]
    assert "my-pd" in compare.stdout
    assert (tmp_path / "cmp" / "my-pd" / "result.nc").is_file()
    report = (tmp_path / "cmp" / "report.md").read_text()
    assert "my-pd: RMS e1" in report
    sweep_file = tmp_path / "kinds.toml"
    sweep_file.write_text(
        'name = "kinds"\nbase = "paper-sine"\nset = ["sim.t_final=3", "sim.sample_rate=10"]\n'
        'chunk_size = 1\n[grid]\n"controller.kind" = ["secure", "my-pd"]\n'
    )
    sweep = subprocess.run(
        [sys.executable, "-m", "phalanx", "sweep", str(sweep_file), "--workers", "2", "-q",
         "--out", str(tmp_path / "store")],
        capture_output=True, text=True, timeout=900, env=env,
    )  # fmt: skip
    assert sweep.returncode == 0, sweep.stderr[-3000:]
    runs = px.open_sweep(tmp_path / "store")
    assert list(runs.status.values) == ["ok", "ok"]
    assert runs.attrs["cell_labels"] == ['controller.kind="secure"', 'controller.kind="my-pd"']
