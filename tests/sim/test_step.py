"""The step seam (phalanx.sim: sense, control, advance) and its drivers: the host loop runs the
scan's run, a plant with a discrete step of its own plugs in, and the continuous engine refuses
it."""

from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import pydantic
import pytest

import phalanx as px
from phalanx import sim
from phalanx.plants._torque import TorqueState
from phalanx.robots._dynamics import RobotParams, velocity_derivative
from phalanx.robots._kinematics import unicycle_rates

pytestmark = pytest.mark.filterwarnings("ignore::phalanx.MetricWarning")


def _runs(scn: px.Scenario):
    """The same built scenario through the scan and through the host loop."""
    built = px.build(scn)
    args = (built.loop, built.hardware, built.y0, built.t_final, built.sample_rate,
            built.sampled, built.guards)  # fmt: skip
    with jax.enable_x64(True):
        return sim.integrate_sampled(*args), sim.integrate_host(*args)


def _assert_close(a, b, tol: float) -> None:
    np.testing.assert_array_equal(a.ts, b.ts)
    for path, x in jax.tree_util.tree_flatten_with_path(a.record)[0]:
        y = b.record
        for p in path:
            y = getattr(y, p.name) if hasattr(p, "name") else y[p.idx]
        np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=0, atol=tol,
                                   err_msg=jax.tree_util.keystr(path))  # fmt: skip


@pytest.mark.slow
def test_the_host_loop_runs_the_scans_run():
    """With every body in JAX, the host-loop driver (one compiled call per event, the carry on
    the host) gives the scan's run: every recorded variable within 1e-12, with sensors, a
    lossy delayed network and staggered phases."""
    scn = px.load_scenario(
        "paper-sine",
        set={"sim.t_final": 3.0, "sim.control_rate": 100, "sim.control_offsets": "staggered",
             "sensors.preset": "small-robot", "network.delay": 0.03, "network.loss": 0.2},
    )  # fmt: skip
    scan, host = _runs(scn)
    assert scan.failure is None and host.failure is None
    assert len(scan.ts) == 301
    _assert_close(scan, host, 1e-12)


class EulerUnicycle(px.Plant):
    """The paper's robot, eqs. (2)-(3), advanced by one semi-implicit Euler step per interval
    (the docs/plugins.md example of a stepped plant)."""

    input: ClassVar = "torque"
    stepping: ClassVar = "step"
    params: RobotParams

    def initial_state(self, pose, velocity):
        return TorqueState(pose=pose, velocity=velocity)

    def pose(self, state):
        return state.pose

    def velocity(self, state, command=None):
        return state.velocity

    def step(self, state, command, disturbance, dt):
        v = state.velocity + dt * velocity_derivative(self.params, state.velocity, command,
                                                      disturbance)  # fmt: skip
        return TorqueState(pose=state.pose + dt * unicycle_rates(state.pose, v), velocity=v)


class NumpyEulerUnicycle(EulerUnicycle):
    """The same step on the host, in numpy (a stand-in for a physics engine)."""

    stepping: ClassVar = "host"

    def host_world(self):
        plant = jax.tree.map(np.asarray, self)
        return _NumpyWorld(plant)


class _NumpyWorld:
    def __init__(self, plant: EulerUnicycle) -> None:
        self.step_jax = jax.jit(jax.vmap(EulerUnicycle.step, in_axes=(0, 0, 0, 0, None)))
        self.plant = plant

    def substeps(self, dt: float) -> int:
        return 1

    def step(self, states, commands, disturbances, dt):
        with jax.enable_x64(True):
            out = self.step_jax(self.plant, states, jnp.asarray(commands),
                                jnp.asarray(disturbances[0]), dt)  # fmt: skip
        return jax.tree.map(np.asarray, out)


class _NoOptions(pydantic.BaseModel):
    pass


def _register(name, cls):
    from phalanx.scenario._plants import build_torque

    def build(options, body):
        return cls(build_torque(options, body).params)

    if name not in px.plant_kinds():
        px.register_plant(name, cls, _NoOptions, build=build)


@pytest.fixture(scope="module")
def stepped_kinds():
    _register("test-euler", EulerUnicycle)
    _register("test-numpy-euler", NumpyEulerUnicycle)
    return "test-euler", "test-numpy-euler"


@pytest.mark.slow
def test_a_stepped_plant_runs_in_the_scan_and_on_the_host(stepped_kinds):
    """A plant with its own discrete step runs in the scan; the same step on the host runs
    through the host loop and agrees with it (numpy and XLA may round sin/cos differently in
    the last bit: 1e-9 over 2 s), and at 1 kHz the Euler body tracks the paper's
    RK4-integrated one within a centimetre."""
    euler, host = stepped_kinds
    base = {"sim.t_final": 2.0, "sim.control_rate": 1000}
    in_scan = px.simulate(px.load_scenario("paper-sine", set={**base, "plant": euler}))
    on_host = px.simulate(px.load_scenario("paper-sine", set={**base, "plant": host}))
    torque = px.simulate(px.load_scenario("paper-sine", set=base))
    np.testing.assert_allclose(on_host.e1.values, in_scan.e1.values, atol=1e-9, equal_nan=True)
    gap = np.nanmax(np.abs(in_scan.e1.values - torque.e1.values))
    assert 0.0 < gap < 0.01


def test_the_continuous_engine_refuses_a_stepped_plant(stepped_kinds):
    with pytest.raises(px.ScenarioError) as err:
        px.load_scenario("paper-sine", set={"plant": stepped_kinds[0]})
    text = str(err.value)
    assert "sim.control_rate" in text and "robot 1" in text and "stepped" in text
    assert text.count("sim.control_rate") == 1 or "\n" not in text.strip()


def test_control_step_is_one_followers_controller():
    """`control_step` is the per-robot core of `control`: for one follower it gives the
    command and signals the fleet's control gives that follower, and its state advanced."""
    built = px.build(px.load_scenario("paper-sine", set={"sim.control_rate": 100}))
    loop, hw = built.loop, built.hardware
    with jax.enable_x64(True):
        carry = sim.initial_state(loop, hw, built.y0)
        ev = (jnp.asarray(0.0), jnp.asarray(0.01), jnp.ones(4, bool), jnp.asarray(True),
              jnp.asarray(0), jnp.asarray(0))  # fmt: skip
        carry, sensed = sim.sense(loop, hw, built.guards, carry, ev)
        tau, _, signals = sim.control_all(loop, hw, built.sampled.stepping, carry.y.ctrl,
                                          sensed.measurement, sensed.received)  # fmt: skip
        group = loop.controllers[0]
        one = jax.tree.map(lambda a: a[2], (group.controller, carry.y.ctrl[0],
                                            sensed.measurement, sensed.received))  # fmt: skip
        out = sim.control_step(*one, hw.period, True)
    np.testing.assert_array_equal(np.asarray(out.command), np.asarray(tau[2]))
    np.testing.assert_array_equal(np.asarray(out.signals.e1), np.asarray(signals.e1[2]))
    assert isinstance(out, sim.ControlOutput)


def test_the_documented_stepped_plant_runs():
    """docs/plugins.md's stepped plant, run as written: registered, refused without a control
    rate, and holding paper-sine's formation at 100 Hz (|e1| < 0.1 m after 5 s)."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "docs" / "plugins.md").read_text()
    section = text.split("### A stepped plant", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert len(code.splitlines()) <= 70  # a short example, not a module
    namespace: dict = {}
    if "discrete-robot" in px.plant_kinds():
        code = code.replace('px.register_plant("discrete-robot"', "(lambda *a, **k: None)(0")
    exec(compile(code, "docs/plugins.md", "exec", dont_inherit=True), namespace)
    ds = namespace["ds"]
    assert float(abs(ds.e1.sel(time=slice(5, None))).max()) < 0.1
    with pytest.raises(px.ScenarioError, match=r"sim\.control_rate"):
        px.load_scenario("paper-sine", set={"plant": "discrete-robot"})


def test_the_host_steppers_halves_make_its_whole_event():
    """HostStepper.sense then .act (where an agent or a remote controller acts) is .event."""
    built = px.build(px.load_scenario("paper-sine", set={"sim.t_final": 0.1,
                                                         "sim.control_rate": 100}))  # fmt: skip
    with jax.enable_x64(True):
        events = sim.run_event_table(built.loop, built.hardware, 0.1, built.sample_rate)
        n_sub = sim.substeps(events, built.sampled, built.loop)

        def stepper():
            return sim.HostStepper(built.loop, built.hardware, built.guards, built.y0, events,
                                   built.sampled, n_sub)  # fmt: skip

        whole, halves = stepper(), stepper()
        for k in range(5):
            a = whole.event(k)
            b = halves.act(k, halves.sense(k))
            assert (a is None) == (b is None)
    for x, y in zip(jax.tree.leaves(whole.carry()), jax.tree.leaves(halves.carry()), strict=True):
        np.testing.assert_array_equal(x, y)
