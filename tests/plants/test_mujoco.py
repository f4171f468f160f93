"""The MuJoCo body (plants/_mujoco.py) against eqs. (2)-(3): open loop in the no-slip regime,
a steady circle, the state round trip, the fleet model against single-robot models, real slip
at low friction, rendering, and the error when mujoco is missing (docs/mujoco.md)."""

from __future__ import annotations

import os
import sys

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from phalanx.plants._mujoco import (
    SOLVER_OPTIONS,
    MujocoMissing,
    MujocoState,
    MujocoUnicycle,
    MujocoWorld,
    ensure_mujoco,
    fleet_mjcf,
)
from phalanx.plants._torque import TorqueState, TorqueUnicycle
from phalanx.robots._dynamics import (
    RobotParams,
    coriolis_matrix,
    damping_matrix,
    paper_robot_params,
)

try:
    ensure_mujoco()  # as the plant does: MUJOCO_GL=egl on a machine without a display
except MujocoMissing:
    pytest.skip("the mujoco extra is not installed", allow_module_level=True)

DT = 0.01  # the control interval: torques held over it, as the sampled engine holds them


def one(params: RobotParams) -> RobotParams:
    """A group of one robot (leaves with a leading axis of 1)."""
    return jax.tree.map(lambda x: jnp.asarray(x)[None], params)


def plant_of(params=None, friction=5.0, **kw) -> MujocoUnicycle:
    params = one(paper_robot_params()) if params is None else params
    g = jnp.shape(params.r)[0]
    return MujocoUnicycle(params=params, friction=jnp.full(g, friction), **kw)


def start(plant, pose, velocity) -> MujocoState:
    s = plant.initial_state(jnp.asarray(pose, jnp.float64), jnp.asarray(velocity, jnp.float64))
    return MujocoState(qpos=np.asarray(s.qpos), qvel=np.asarray(s.qvel))


def roll(plant, world, state, commands, disturbance=None):
    """Step `world` once per row of `commands` (steps, G, 2); the states after each step.
    `disturbance(t)` (G, 2) is sampled at each physics substep's start."""
    n = world.substeps(DT)
    g = commands.shape[1]
    qpos, qvel = [], []
    for k, command in enumerate(commands):
        t = k * DT + np.arange(n) * DT / n
        dist = np.zeros((n, g, 2)) if disturbance is None else disturbance(t)
        state = world.step(state, command, dist, DT)
        qpos.append(state.qpos)
        qvel.append(state.qvel)
    return MujocoState(qpos=jnp.asarray(np.stack(qpos)), qvel=jnp.asarray(np.stack(qvel)))


# --- open loop: the same torques on MuJoCo and on eqs. (2)-(3) --------------------------------


def torque_profile(t):
    """(steps, 2) [N m]: sines and steps per wheel, 0.15-1.4 m/s and |omega| <= 0.75 rad/s."""
    right = 30 + 15 * np.sin(2 * np.pi * 0.3 * t) + 8 * np.sin(2 * np.pi * 1.1 * t + 1)
    left = 30 + 12 * np.sin(2 * np.pi * 0.5 * t + 2) + 6 * np.sin(2 * np.pi * 1.7 * t)
    return np.stack([right + 10 * ((t >= 4) & (t < 7)), left - 10 * (t >= 6)], -1)


def tau_d(t, xp=np):
    """A small wheel disturbance [N m], (..., 2)."""
    return xp.stack([1.0 * xp.sin(2 * np.pi * 0.7 * t), 0.8 * xp.cos(2 * np.pi * 0.9 * t)], -1)


def torque_plant_reference(params, pose0, velocity0, commands):
    """Eqs. (2)-(3) by diffrax (Tsit5, rtol 1e-11), torque held per interval; (steps, 5)."""
    plant = TorqueUnicycle(params)

    def field(t, y, command):
        rates = plant.rates(TorqueState(y[:3], y[3:]), command, tau_d(t, jnp))
        return jnp.concatenate([rates.pose, rates.velocity])

    @jax.jit
    def run(y0, commands):
        def interval(y, xs):
            t0, command = xs
            y1 = diffrax.diffeqsolve(
                diffrax.ODETerm(field), diffrax.Tsit5(), t0, t0 + DT, DT / 4, y, args=command,
                stepsize_controller=diffrax.PIDController(rtol=1e-11, atol=1e-12),
            ).ys[-1]  # fmt: skip
            return y1, y1

        times = jnp.arange(commands.shape[0]) * DT
        return jax.lax.scan(interval, y0, (times, commands))[1]

    return np.asarray(run(jnp.concatenate([pose0, velocity0]), jnp.asarray(commands)))


@pytest.mark.parametrize("integrator", ["implicitfast", "rk4"])
def test_open_loop_matches_eqs_2_and_3_without_slip(integrator):
    """10 s of rich torques at friction 5 (no slip): v within 1 % of its range, omega within
    1 % of its peak, the axle centre within 1 cm, at every 10 ms sample."""
    params = paper_robot_params()
    pose0, velocity0 = jnp.array([0.5, -1.0, 0.3]), jnp.zeros(2)
    commands = torque_profile(np.arange(1000) * DT)
    ref = torque_plant_reference(params, pose0, velocity0, commands)
    plant = plant_of(friction=5.0, integrator=integrator)
    states = roll(
        plant,
        plant.host_world(),
        start(plant, pose0[None], velocity0[None]),
        commands[:, None, :],
        lambda t: tau_d(t)[:, None, :],
    )
    pose, velocity = np.asarray(plant.pose(states))[:, 0], np.asarray(plant.velocity(states))[:, 0]
    v_err = np.max(np.abs(velocity[:, 0] - ref[:, 3])) / np.ptp(ref[:, 3])
    w_err = np.max(np.abs(velocity[:, 1] - ref[:, 4])) / np.max(np.abs(ref[:, 4]))
    pos_err = np.max(np.hypot(*(pose[:, :2] - ref[:, :2]).T))
    theta_err = np.max(np.abs(pose[:, 2] - ref[:, 2]))
    print(
        f"{integrator}: v {v_err:.2e} of its range, omega {w_err:.2e} of its peak, "
        f"position {pos_err * 1e3:.2f} mm, theta {theta_err:.2e} rad"
    )
    assert np.ptp(ref[:, 3]) > 1.0 and np.max(np.abs(ref[:, 4])) > 0.5  # a rich motion
    assert v_err < 0.01 and w_err < 0.01
    assert pos_err < 0.01


def test_steady_torques_trace_a_circle():
    """The torques that hold (v, omega) by eq. (3) at steady state, D v + C(v) v = tau, from
    that velocity: a circle of radius v / omega about the point it predicts (one turn)."""
    params = paper_robot_params()
    v, omega = 1.0, 0.5
    vel = jnp.array([v, omega])
    tau = np.asarray(coriolis_matrix(params, vel) @ vel + damping_matrix(params) @ vel)
    pose0 = np.array([1.0, 2.0, 0.4])
    plant = plant_of(friction=5.0)
    steps = int(np.ceil(2 * np.pi / omega / DT))
    states = roll(
        plant,
        plant.host_world(),
        start(plant, pose0[None], vel[None]),
        np.broadcast_to(tau, (steps, 1, 2)),
    )
    pose, velocity = np.asarray(plant.pose(states))[:, 0], np.asarray(plant.velocity(states))[:, 0]
    radius = v / omega
    centre = pose0[:2] + radius * np.array([-np.sin(pose0[2]), np.cos(pose0[2])])
    distance = np.hypot(*(pose[:, :2] - centre).T)
    fitted = np.mean(pose[:, :2], axis=0)  # the mean of one full turn: the actual centre
    print(
        f"radius error {np.max(np.abs(distance - radius)) * 1e3:.2f} mm, centre error "
        f"{np.hypot(*(fitted - centre)) * 1e3:.2f} mm, speed error "
        f"{np.max(np.abs(velocity - [v, omega])):.2e}"
    )
    assert np.max(np.abs(distance - radius)) < 5e-3
    assert np.hypot(*(fitted - centre)) < 5e-3
    np.testing.assert_allclose(velocity, np.broadcast_to([v, omega], velocity.shape), atol=2e-3)


# --- the state, the fleet model, slip ----------------------------------------------------------


@pytest.mark.parametrize(
    "pose, velocity",
    [([0.0, 0.0, 0.0], [0.0, 0.0]), ([3.0, -2.0, 2.5], [1.5, -0.7]), ([-1, 4, -3.1], [-0.4, 2])],
)
def test_initial_state_round_trip(pose, velocity):
    # one robot, as the engine vmaps a group: scalar leaves
    plant = MujocoUnicycle(params=paper_robot_params(), friction=jnp.asarray(5.0))
    state = jax.jit(lambda pose, vel: plant.initial_state(pose, vel))(
        jnp.asarray(pose, jnp.float64), jnp.asarray(velocity, jnp.float64)
    )
    np.testing.assert_allclose(plant.pose(state), pose, atol=1e-12)
    np.testing.assert_allclose(plant.velocity(state), velocity, atol=1e-12)
    # the wheels roll without slip: r * wheel rate = v -/+ R omega (right at y = -R)
    p = paper_robot_params()
    v, omega = velocity
    np.testing.assert_allclose(
        np.asarray(state.qvel[6:]) * float(p.r), [v + p.R * omega, v - p.R * omega], atol=1e-12
    )


def varied_params(g: int) -> RobotParams:
    """g robots of different geometry, mass, inertia and damping (robot 0 the paper's)."""
    p = paper_robot_params()
    scale = 1.0 + 0.15 * jnp.arange(g)
    return RobotParams(
        R=p.R * scale, r=p.r / scale, c=p.c * scale[::-1], m_b=p.m_b * scale, m_w=p.m_w * scale,
        J_c=p.J_c * scale, J_w=p.J_w * scale, J_m=p.J_m * scale[::-1], d1=p.d1 * scale,
        d2=p.d2 / scale,
    )  # fmt: skip


@pytest.mark.parametrize("tolerance", [None, 0.0])
def test_fleet_model_equals_single_robot_models(tolerance):
    """Three robots of different parameters and friction (the third slips) in one model move
    as each alone. The constraint solver stops on its tolerance (1e-8 on its cost) at other
    iterates in a larger problem, so they agree to ~1e-7 m and ~3e-5 m/s where a wheel slips;
    with the tolerance 0 (iterate until no progress: 3 times the cost) to round-off."""
    g = 3
    params = varied_params(g)
    friction = jnp.array([5.0, 1.0, 0.3])
    solver = dict(SOLVER_OPTIONS) if tolerance is None else {**SOLVER_OPTIONS, "tolerance": "0"}
    fleet = MujocoUnicycle(params=params, friction=friction)
    poses = np.array([[0.0, 0.0, 0.0], [5.0, 1.0, 1.0], [-3.0, 2.0, -2.0]])
    vels = np.array([[0.5, 0.1], [1.0, -0.3], [0.0, 0.0]])
    t = np.arange(50)[:, None] * DT
    commands = np.stack(
        [np.hstack([20 + 10 * np.sin(3 * t + k), 25 - 5 * k + 0 * t]) for k in range(g)], 1
    )
    world = MujocoWorld(fleet_mjcf(params, friction, solver=solver), fleet.timestep)
    states = roll(fleet, world, start(fleet, poses, vels), commands)
    atol_q, atol_v = (1e-6, 1e-4) if tolerance is None else (1e-12, 1e-12)
    for k in range(g):
        one_params = jax.tree.map(lambda x, k=k: x[k : k + 1], params)
        single = MujocoUnicycle(params=one_params, friction=friction[k : k + 1])
        alone_world = MujocoWorld(
            fleet_mjcf(one_params, friction[k : k + 1], solver=solver), fleet.timestep
        )
        alone = roll(
            single, alone_world, start(single, poses[k : k + 1], vels[k : k + 1]),
            commands[:, k : k + 1],
        )  # fmt: skip
        dq = np.max(np.abs(states.qpos[:, k] - alone.qpos[:, 0]))
        dv = np.max(np.abs(states.qvel[:, k] - alone.qvel[:, 0]))
        print(f"tolerance {tolerance}, robot {k}: fleet - single, qpos {dq:.1e}, qvel {dv:.1e}")
        assert dq < atol_q and dv < atol_v


def test_wheels_slip_at_low_friction():
    """Friction 0.05 and 40 N m per wheel (267 N of traction asked per wheel, 6 N available):
    the wheels spin up far faster than the robot moves."""
    plant = plant_of(friction=0.05)
    states = roll(
        plant,
        plant.host_world(),
        start(plant, np.zeros((1, 3)), np.zeros((1, 2))),
        np.full((100, 1, 2), 40.0),
    )
    v = np.asarray(plant.velocity(states))[-1, 0, 0]
    surface = float(paper_robot_params().r) * np.asarray(states.qvel)[-1, 0, 6:]
    print(f"after 1 s: v {v:.3f} m/s, wheel surface speeds {surface} m/s")
    # the friction on the wheels still pushes it, mu (2 N_wheel) / m = 0.37 m/s^2
    assert 0.3 < v < 0.45
    assert np.all(surface > 2.5 * v)  # spinning at the rate the damping allows, 40/d1 rad/s
    # the same torques at friction 5: no slip (the contact's creep: below 1 % of the speed)
    grip = plant_of(friction=5.0)
    states = roll(
        grip,
        grip.host_world(),
        start(grip, np.zeros((1, 3)), np.zeros((1, 2))),
        np.full((100, 1, 2), 40.0),
    )
    v = np.asarray(grip.velocity(states))[-1, 0, 0]
    surface = float(paper_robot_params().r) * np.asarray(states.qvel)[-1, 0, 6:]
    np.testing.assert_allclose(surface, [v, v], rtol=0.01)


def test_step_contract():
    plant = plant_of(friction=1.0)
    world = plant.host_world()
    state = start(plant, np.zeros((1, 3)), np.array([[1.0, 0.2]]))
    assert world.substeps(0.01) == 10 and world.substeps(0.0105) == 11
    assert world.substeps(0.0) == 0 and world.substeps(1e-4) == 1
    assert world.step(state, np.ones((1, 2)), np.zeros((0, 1, 2)), 0.0) is state
    # a function of its inputs: the same call twice gives the same bits, whatever came between
    a = world.step(state, np.full((1, 2), 10.0), np.zeros((10, 1, 2)), 0.01)
    world.step(a, np.full((1, 2), -30.0), np.ones((10, 1, 2)), 0.01)
    b = world.step(state, np.full((1, 2), 10.0), np.zeros((10, 1, 2)), 0.01)
    np.testing.assert_array_equal(a.qpos, b.qpos)
    np.testing.assert_array_equal(a.qvel, b.qvel)
    # a disturbance held over the interval is the same as one given per substep
    held = np.full((10, 1, 2), 0.5)
    varying = held.copy()
    varying[9] += 1e-300  # differs, so step takes its per-substep path
    c = world.step(state, np.full((1, 2), 10.0), held, 0.01)
    d = world.step(state, np.full((1, 2), 10.0), varying, 0.01)
    np.testing.assert_array_equal(c.qvel, d.qvel)
    # tau_d acts against tau (eq. 3): tau - tau_d applied, tau_d = tau leaves only the damping
    e = world.step(state, np.full((1, 2), 10.0), np.full((10, 1, 2), 10.0), 0.01)
    f = world.step(state, np.zeros((1, 2)), np.zeros((10, 1, 2)), 0.01)
    np.testing.assert_allclose(e.qvel, f.qvel, atol=1e-12)
    with pytest.raises(NotImplementedError, match="host"):
        plant.rates(state, jnp.zeros(2), jnp.zeros(2))


def test_mujoco_plant_kind_builds_from_a_scenario():
    from phalanx.scenario._build import _plant_groups
    from phalanx.scenario._load import load_scenario

    scn = load_scenario(
        "paper-sine",
        ['plant={kind="mujoco", friction=2.0, integrator="rk4"}', "sim.control_rate=100"],
    )
    groups = _plant_groups(scn, list(scn.robots)[1:])
    plant = groups[0].plant
    assert isinstance(plant, MujocoUnicycle) and plant.integrator == "rk4"
    np.testing.assert_array_equal(plant.friction, np.full(len(groups[0].slots), 2.0))
    assert plant.host_world().n_robots == len(groups[0].slots)


def test_missing_mujoco_is_a_one_line_phalanx_error(monkeypatch):
    from phalanx.scenario._plants import MujocoPlantSpec, build_mujoco

    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco raises ImportError
    with pytest.raises(MujocoMissing, match=r'pip install -e "\.\[mujoco\]"') as info:
        build_mujoco(MujocoPlantSpec(), paper_robot_params())
    assert "\n" not in str(info.value) and info.value.__cause__ is None


def test_render_one_frame():
    plant = MujocoUnicycle(params=varied_params(2), friction=jnp.ones(2))
    world = plant.host_world()
    state = start(plant, np.array([[0.0, 0.0, 0.0], [3.0, 1.0, 1.0]]), np.zeros((2, 2)))
    try:
        image = world.render(state, width=160, height=120)
    except MujocoMissing as e:
        if os.environ.get("PHALANX_REQUIRE_GL"):  # CI installs EGL: there it must render
            raise
        pytest.skip(str(e))
    world.close()
    assert image.shape == (120, 160, 3) and image.dtype == np.uint8
    assert image.std() > 10  # not blank: floor, chassis and wheels
