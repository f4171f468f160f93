"""phalanx.env.FormationEnv on the MuJoCo body: the host-loop step cut at one follower's
samples reproduces `simulate`, and a new seed compiles nothing."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import phalanx as px
from phalanx import sim

pytest.importorskip("mujoco", reason="the mujoco plant's tests need pip install -e '.[mujoco]'")

from phalanx.env import FormationEnv

SCENARIO = {"sim.control_rate": 100, "sim.t_final": 0.5, "plant.kind": "mujoco",
            "plant.friction": 5.0}  # fmt: skip


def test_the_env_on_mujoco_reproduces_simulate():
    """Fed its own controller's torques (from the observation alone, by the public
    control_step), the env's follower 3 has simulate's e1 at every sample (both call MuJoCo
    back from their compiled step)."""
    scn = px.load_scenario("paper-sine", set=SCENARIO)
    env = FormationEnv(scn, follower=3)
    loop, exact = env.built.loop, env.built.sampled.exact_filters
    group = next(g for g in loop.controllers if env.slot in g.slots)
    ctrl = jax.tree.map(lambda a: a[group.slots.index(env.slot)], group.controller)
    e1 = []
    with jax.enable_x64(True):
        obs, info = env.reset(seed=0)
        state = ctrl.initial_state(*env.controller_inputs(obs))
        while True:
            out = sim.control_step(ctrl, state, *env.controller_inputs(obs), env.period, exact)
            state = out.state
            obs, _, terminated, truncated, info = env.step(np.asarray(out.command))
            e1.append(info["e1"])
            if terminated or truncated:
                break
    assert not terminated and len(e1) == 50
    ref = px.simulate(scn.replace(["sim.seed=0"])).e1.sel(robot=3)
    ref = ref.sel(time=env.times[1:], method="nearest")
    np.testing.assert_allclose(ref.time.values, env.times[1:], atol=1e-12)
    np.testing.assert_allclose(e1, ref.values, rtol=0, atol=1e-9)

    program = env._program
    env.reset(seed=1)  # another seed: another build, the same compiled program
    assert env._program is program


def _encoder_and_true_speed(friction: float) -> tuple[np.ndarray, np.ndarray]:
    """(v from the encoders, the true v) of every follower at t = 0.2 s of paper-sine's
    start-up on MuJoCo (exact sensors but 4096-count encoders)."""
    scn = px.load_scenario("paper-sine", set={**SCENARIO, "plant.friction": friction,
                                              "sensors.encoder_counts": 4096})  # fmt: skip
    built = px.build(scn)
    events = sim.run_event_table(built.loop, built.hardware, 0.3, built.sample_rate)
    with jax.enable_x64(True):
        n_sub = sim.substeps(events, built.sampled, built.loop)
        stepper = sim.HostStepper(built.loop, built.hardware, built.guards, built.y0, events,
                                  built.sampled, n_sub)  # fmt: skip
        k = int(np.argmin(np.abs(events.time - 0.2)))
        for i in range(k):
            stepper.event(i)
        sensed = stepper.sensed(stepper.sense(k))
    rows = np.array(built.loop.followers)
    return np.asarray(sensed.measurement.velocity)[:, 0], np.asarray(sensed.truth.velocities)[
        rows, 0
    ]


def test_the_encoders_count_the_wheels_so_they_see_slip():
    """The encoders of a MuJoCo body count its hinges' angles. Gripping (friction 100: the
    start-up asks for up to ~800 N m per wheel, which slips even at friction 5), they give the
    body's speed to within the encoders' 2.3 cm/s quantum at 100 Hz and one period's lag in the
    start-up's acceleration; on ice the wheels spin and the encoders report far more than the
    body moves."""
    grip_enc, grip_true = _encoder_and_true_speed(100.0)
    ice_enc, ice_true = _encoder_and_true_speed(0.05)
    assert np.max(np.abs(grip_enc - grip_true)) < 0.25
    assert np.max(ice_enc - ice_true) > 1.0


@pytest.mark.slow
def test_the_host_loop_and_the_scan_step_mujoco_alike():
    """The two drivers of a MuJoCo run: the scan that calls MuJoCo back from its compiled step
    (what simulate uses) and the host loop that steps it between compiled calls give the same
    run (7.7e-14 m apart in e1 over 10 s when measured; 1e-9 asserted over 1 s)."""
    scn = px.load_scenario("paper-sine", set={**SCENARIO, "sim.t_final": 1.0})
    b = px.build(scn)
    args = (b.loop, b.hardware, b.y0, b.t_final, b.sample_rate, b.sampled, b.guards)
    with jax.enable_x64(True):
        scan, host = sim.integrate_sampled(*args), sim.integrate_host(*args)
    assert scan.failure is None and host.failure is None
    np.testing.assert_array_equal(scan.ts, host.ts)
    for name in ("pose", "velocity", "e1", "e2", "tau"):
        np.testing.assert_allclose(getattr(host.record, name), getattr(scan.record, name),
                                   rtol=0, atol=1e-9, err_msg=name)  # fmt: skip
