"""The Plant seam: the torque-level unicycle (eqs. 2-3, the default) and the kinematic
unicycle, each through the interface the closed loop uses, and a scenario on each."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phalanx._errors import ScenarioError
from phalanx.io._results import to_dataset
from phalanx.plants._kinematic import KinematicState, KinematicUnicycle
from phalanx.plants._torque import TorqueState, TorqueUnicycle
from phalanx.robots._dynamics import paper_robot_params, velocity_derivative
from phalanx.robots._kinematics import unicycle_rates
from phalanx.scenario._build import build
from phalanx.scenario._load import load_scenario
from phalanx.sim._simulate import integrate

finite = st.floats(-5.0, 5.0, allow_nan=False, allow_subnormal=False)  # XLA flushes subnormals
vec = lambda n: st.lists(finite, min_size=n, max_size=n)  # noqa: E731


@settings(max_examples=50, deadline=None)
@given(pose=vec(3), velocity=vec(2), tau=vec(2), tau_d=vec(2))
def test_torque_plant_is_eqs_2_and_3(pose, velocity, tau, tau_d):
    plant = TorqueUnicycle(paper_robot_params())
    pose, velocity, tau, tau_d = map(jnp.asarray, (pose, velocity, tau, tau_d))
    state = plant.initial_state(pose, velocity)
    rates = plant.rates(state, tau, tau_d)
    np.testing.assert_array_equal(rates.pose, unicycle_rates(pose, velocity))
    np.testing.assert_array_equal(
        rates.velocity, velocity_derivative(paper_robot_params(), velocity, tau, tau_d)
    )
    np.testing.assert_array_equal(plant.velocity(state, None), velocity)
    np.testing.assert_array_equal(plant.pose(state), pose)


@settings(max_examples=50, deadline=None)
@given(
    pose=vec(3), command=st.lists(st.floats(-50, 50, allow_subnormal=False), min_size=2, max_size=2)
)
def test_kinematic_plant_moves_with_the_saturated_command(pose, command):
    plant = KinematicUnicycle(v_max=jnp.asarray(2.0), w_max=jnp.asarray(4.0))
    pose, command = jnp.asarray(pose), jnp.asarray(command)
    state = plant.initial_state(pose, jnp.zeros(2))
    applied = jnp.array([np.clip(command[0], -2.0, 2.0), np.clip(command[1], -4.0, 4.0)])
    np.testing.assert_array_equal(plant.velocity(state, command), applied)
    np.testing.assert_array_equal(
        plant.rates(state, command, jnp.zeros(2)).pose, unicycle_rates(pose, applied)
    )


def test_kinematic_state_is_the_pose_only():
    plant = KinematicUnicycle(v_max=jnp.asarray(2.0), w_max=jnp.asarray(4.0))
    state = plant.initial_state(jnp.ones(3), jnp.zeros(2))
    assert isinstance(state, KinematicState)
    assert jax.tree.leaves(state)[0].shape == (3,)
    assert isinstance(TorqueUnicycle(paper_robot_params()).initial_state(jnp.ones(3), jnp.ones(2)),
                      TorqueState)  # fmt: skip


@pytest.fixture(scope="module")
def mixed():
    """paper-sine, 12 s, robots 1 and 3 kinematic, robots 2 and 4 on the torque plant."""
    scn = load_scenario(
        "paper-sine",
        ["sim.t_final=12", 'robots[1].plant="kinematic"', 'robots[3].plant="kinematic"'],
    )
    built = build(scn)
    traj = integrate(built.loop, built.y0, built.t_final, built.sample_rate, built.settings,
                    built.guards)  # fmt: skip
    return built, to_dataset(built, traj), traj


@pytest.mark.slow
def test_mixed_fleet_has_one_plant_group_per_kind(mixed):
    built, _, traj = mixed
    assert traj.failure is None
    kinds = {type(g.plant).__name__: g.slots for g in built.loop.plants}
    assert kinds == {"KinematicUnicycle": (0, 2), "TorqueUnicycle": (1, 3)}


@pytest.mark.slow
def test_kinematic_followers_move_with_their_filtered_virtual_control(mixed):
    _, ds, _ = mixed
    for rid in (1, 3):
        r = ds.sel(robot=rid)
        # the secure controller's velocity command
        alpha_f = np.stack([r.alpha_f_v.values, r.alpha_f_w.values], -1)
        applied = np.stack([np.clip(alpha_f[:, 0], -2, 2), np.clip(alpha_f[:, 1], -4, 4)], -1)
        np.testing.assert_allclose(np.stack([r.v, r.omega], -1), applied, rtol=0, atol=1e-12)
        assert np.isnan(r.tau.values).all() and np.isnan(r.tau_d.values).all()  # none applied
    for rid in (2, 4):
        assert np.isfinite(ds.sel(robot=rid).tau.values).all()


@pytest.mark.slow
def test_kinematic_paper_sine_holds_the_formation(mixed):
    _, ds, _ = mixed
    late = ds.sel(time=slice(10, None), robot=[1, 2, 3, 4])
    assert float(np.sqrt((late.e1**2).mean("time")).max()) < 0.03
    assert float(np.sqrt((late.e2**2).mean("time")).max()) < 0.03


@pytest.mark.parametrize(
    ("overrides", "path", "fragment"),
    [
        (['robots[0].plant="torque"'], "robots[0].plant", "root leader"),
        (['robots[1].plant="kinematic"', "robots[1].velocity=[0.5, 0]"], "robots[1].velocity",
         "no velocity of its own"),
        (['robots[1].plant="kinematic"', "disturbances[0].robots=[1]"], "disturbances[0].robots",
         "no wheel torque"),
        (['robots[1].plant="wheeled"'], "robots[1].plant", "unknown kind 'wheeled'"),
        (['robots[1].plant={kind="kinematic", v_maxx=1}'], "robots[1].plant.v_maxx",
         "did you mean 'v_max'"),
        (["plant.v_max=1"], "plant.v_max", "unknown key"),
    ],
)  # fmt: skip
def test_plant_problems_are_reported_with_their_key(overrides, path, fragment):
    with pytest.raises(ScenarioError) as info:
        load_scenario("paper-sine", overrides)
    assert any(p.path == path and fragment in p.message for p in info.value.problems), (
        info.value.render()
    )
