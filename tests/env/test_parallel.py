"""phalanx.env.FormationParallelEnv: every follower an agent on the same engine cut as
FormationEnv. Agents that send their own controllers' torques reproduce `phalanx.simulate`
for every follower; PettingZoo's own API and seed tests pass with every warning an error; a
guard failure ends every agent; bad input is refused clearly."""

from __future__ import annotations

import warnings

import jax
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import phalanx as px
from phalanx.env import EnvError, FormationParallelEnv, agent_name

from .test_env import IDEAL, _agree

SCN = px.load_scenario("paper-sine", IDEAL)


@pytest.fixture(scope="module")
def env():
    return FormationParallelEnv(SCN)


def _own_controllers(env: FormationParallelEnv):
    """Each agent's follower's own controller (its row of its group) as a jitted policy of
    its observation, its state advanced as the engine does (`sampled_update`)."""
    loop, settings = env.built.loop, env.built.sampled
    assert settings is not None
    policies = {}
    for agent, slot in zip(env.possible_agents, env.slots, strict=True):
        group = next(g for g in loop.controllers if slot in g.slots)
        ctrl = jax.tree.map(lambda a, s=slot, g=group: a[g.slots.index(s)], group.controller)

        @jax.jit
        def step(state, m, received, ctrl=ctrl):
            tau, state_dot, _ = ctrl(state, m, received)
            return tau, ctrl.sampled_update(state, state_dot, env.period, settings.exact_filters)

        policies[agent] = (ctrl.initial_state, step)
    return policies


def test_own_controllers_reproduce_simulate_for_every_follower(env):
    assert env.possible_agents == ["follower_1", "follower_2", "follower_3", "follower_4"]
    policies = _own_controllers(env)
    obs, infos = env.reset(seed=0)
    states = {a: policies[a][0](*env.controller_inputs(a, obs[a])) for a in env.agents}
    e1 = {a: [infos[a]["e1"]] for a in env.agents}
    tau: dict[str, list] = {a: [] for a in env.agents}
    times = [infos["follower_1"]["t"]]
    while env.agents:
        actions = {}
        for a in env.agents:
            command, states[a] = policies[a][1](states[a], *env.controller_inputs(a, obs[a]))
            actions[a] = np.asarray(command)
        obs, _, terminations, truncations, infos = env.step(actions)
        assert not any(terminations.values())
        times.append(infos["follower_1"]["t"])
        for a in infos:
            e1[a].append(infos[a]["e1"])
            tau[a].append(infos[a]["tau"])
    assert all(truncations.values()) and env.agents == []
    ds = px.simulate(SCN)
    np.testing.assert_array_equal(ds.time.values, times)
    for a, robot in zip(env.possible_agents, env.followers, strict=True):
        run = ds.sel(robot=robot)
        assert np.max(np.abs(e1[a])) > 0.1  # a transient, not a formation at rest
        _agree(np.asarray(e1[a]), run.e1.values, np.asarray(tau[a]), run.tau.values[:-1])


def test_pettingzoos_api_test_passes_without_a_warning(env):
    """Random torques up to the bound: the fleet may fail a guard (every agent terminated)
    or reach t_final (every agent truncated), twice."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(env, num_cycles=200)


def test_pettingzoos_seed_test_passes_with_learning_spaces():
    """Two envs made alike, seeded alike, step alike (normalised actions, bounded
    observations; every observation in its space)."""

    def make():
        return FormationParallelEnv(SCN, normalize_actions=True, bound_observations=True)

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_seed_test(make, num_cycles=50)
    env = make()
    obs, _ = env.reset(seed=3)
    for _ in range(20):
        assert all(o in env.observation_space(a) for a, o in obs.items())
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
    assert env.action_space("follower_2").high.tolist() == [1.0, 1.0]
    assert env.observation_space("follower_2") is env.observation_space("follower_2")


def test_a_guard_failure_terminates_every_agent():
    env = FormationParallelEnv(px.load_scenario("paper-sine", [*IDEAL, "sim.max_speed=15"]))
    env.reset(seed=0)
    for _ in range(30):
        actions = {a: np.array([1e3, 1e3]) if a == "follower_2" else np.zeros(2)
                   for a in env.agents}  # fmt: skip
        _, _, terminations, truncations, infos = env.step(actions)
        if not env.agents:
            break
    assert env.agents == [] and all(terminations.values()) and not any(truncations.values())
    assert set(terminations) == set(env.possible_agents)
    assert "robot 2" in (infos["follower_1"]["failure"] or "")
    with pytest.raises(EnvError, match="after the episode ended"):
        env.step({})


def test_state_and_frames_show_the_whole_fleet():
    env = FormationParallelEnv(SCN, render_mode="rgb_array")
    env.reset(seed=0)
    state = env.state()
    assert state.shape == (5, 3) and state in env.state_space
    np.testing.assert_allclose(state[0], [0.0, 0.0, np.pi / 4], atol=1e-12)  # the leader
    frame = env.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8
    orange = np.all(np.abs(frame.astype(int) - (255, 127, 14)) <= 2, axis=-1)
    assert orange.sum() > 100  # four agents' robots


def test_agents_must_share_their_sampling_instants():
    staggered = px.load_scenario("paper-sine", [*IDEAL, "sim.control_offsets='staggered'"])
    with pytest.raises(EnvError, match="sample at different instants"):
        FormationParallelEnv(staggered)


@pytest.mark.parametrize(
    ("actions", "message"),
    [
        ({"follower_1": np.zeros(2)}, "no action for follower_2, follower_3, follower_4"),
        ({**{agent_name(k): np.zeros(2) for k in (1, 2, 3, 4)}, "follower_9": np.zeros(2)},
         r"actions for \['follower_9'\], which are not agents"),
        ({agent_name(k): np.zeros(2) for k in (1, 2, 3, 4)} | {"follower_3": [np.nan, 0]},
         "the action of follower_3 must be finite"),
        ([np.zeros(2)] * 4, "actions is a dict of agent name -> action"),
    ],
)  # fmt: skip
def test_bad_actions_are_refused(env, actions, message):
    env.reset(seed=0)
    with pytest.raises(EnvError, match=message):
        env.step(actions)


def test_bad_followers_are_refused():
    with pytest.raises(EnvError, match="follower 0 is the root leader"):
        FormationParallelEnv(SCN, followers=[0, 1])
    with pytest.raises(EnvError, match="distinct robot ids"):
        FormationParallelEnv(SCN, followers=[1, 1])
    with pytest.raises(EnvError, match="'follower_7' is not an agent"):
        FormationParallelEnv(SCN, followers=[2]).action_space("follower_7")


def test_a_subset_of_followers_are_the_agents():
    """The other followers stay on their own controllers (the engine's, as in FormationEnv)."""
    env = FormationParallelEnv(SCN, followers=(4, 2))
    assert env.possible_agents == ["follower_4", "follower_2"] and env.slots == (3, 1)
    assert env.action_spaces["follower_4"] is env.action_space("follower_4")
