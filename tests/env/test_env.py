"""phalanx.env.FormationEnv is the sampled-data engine cut at one follower's samples: a policy
that sends that follower's own secure-controller torques, computed outside the env from the
observation alone, reproduces `phalanx.simulate` bit for bit; a seed replays an episode; a
guard failure terminates it; Gymnasium's own checker passes; bad input is refused clearly."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import gymnasium as gym
import jax
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import phalanx as px
from phalanx.env import OBSERVATION, EnvError, FormationEnv

# the attack on v starts at 0.505 s, between two samples: a jump of the vector field inside the
# episode, which the env's event table must treat as simulate's does
IDEAL = ["sim.control_rate=100", "sim.t_final=1", "attacks[0].signal.start=0.505"]
# what a small robot senses (noise, quantisation, 4096-count encoders) over a lossy network:
# everything a seed draws
NOISY = ["sim.control_rate=100", "sim.t_final=0.3", "sensors.preset='small-robot'",
         "network.loss=0.2", "network.jitter=0.004"]  # fmt: skip
DOCS = Path(__file__).resolve().parents[2] / "docs" / "env.md"


@pytest.fixture(scope="module")
def ideal_env():
    return FormationEnv(px.load_scenario("paper-sine", IDEAL), follower=3)


@pytest.fixture(scope="module")
def noisy_env():
    return FormationEnv(px.load_scenario("paper-sine", NOISY), follower=3)


def _secure_policy(env: FormationEnv):
    """The follower's own SecureController (its row of its group in the built loop) as a
    policy of the observation: (initial state, one jitted step (state, m, received) -> (tau,
    next state)), the state advanced as the engine does (`sampled_update`)."""
    loop, settings = env.built.loop, env.built.sampled
    assert settings is not None
    group = next(g for g in loop.controllers if env.slot in g.slots)
    row = group.slots.index(env.slot)
    ctrl = jax.tree.map(lambda a: a[row], group.controller)

    @jax.jit
    def step(state, m, received):
        tau, state_dot, _ = ctrl(state, m, received)
        next_state = ctrl.sampled_update(state, state_dot, env.period, settings.exact_filters)
        return tau, next_state

    return ctrl.initial_state, step


def _rollout(env: FormationEnv, seed: int | None = None):
    """(times, obs, e1, tau, rewards) of one episode under the follower's own controller."""
    obs, info = env.reset(seed=seed)
    initial_state, policy = _secure_policy(env)
    state = initial_state(*env.controller_inputs(obs))
    times, observations, e1, taus, rewards = [info["t"]], [obs], [info["e1"]], [], []
    while True:
        tau, state = policy(state, *env.controller_inputs(obs))
        obs, reward, terminated, truncated, info = env.step(np.asarray(tau))
        times.append(info["t"])
        observations.append(obs)
        e1.append(info["e1"])
        taus.append(info["tau"])
        rewards.append(reward)
        assert not terminated
        if truncated:
            return tuple(map(np.asarray, (times, observations, e1, taus, rewards)))


def test_own_controller_torques_reproduce_simulate(ideal_env):
    times, obs, e1, taus, _ = _rollout(ideal_env)
    ds = px.simulate(px.load_scenario("paper-sine", IDEAL)).sel(robot=3)
    np.testing.assert_array_equal(times, ideal_env.times)
    np.testing.assert_array_equal(ds.time.values, times)  # outputs at the follower's samples
    assert np.max(np.abs(e1)) > 0.1  # a transient, not a formation at rest
    _agree(e1, ds.e1.values, taus, ds.tau.values[:-1])  # tau: the command held from each sample
    np.testing.assert_allclose(obs[:, 0], ds.l.values, rtol=0, atol=1e-12)  # ideal sensors


def _agree(e1, e1_sim, tau, tau_sim):
    """The same events and engine functions: e1 to round-off (bit for bit here over the first
    second), the torques to a few units in the last place (the policy's unbatched controller
    rounds a little differently from the engine's vmapped one)."""
    np.testing.assert_allclose(e1, e1_sim, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tau, tau_sim, rtol=1e-13, atol=1e-12)


@pytest.mark.slow  # about 13 s on a loaded 2-core machine: slow only for the fast tier's budget
def test_staggered_phases_reproduce_simulate():
    """With staggered phases the other followers' instants fall between the agent's samples
    (three events per step here), which the compiled step runs as the engine does."""
    scn = px.load_scenario(
        "paper-sine", [*IDEAL, "sim.t_final=0.5", "sim.control_offsets='staggered'"]
    )
    env = FormationEnv(scn, follower=1)  # slot 0: phase 0, its first sample at t = 0
    times, _, e1, taus, _ = _rollout(env)
    ds = px.simulate(scn).sel(robot=1)
    np.testing.assert_array_equal(ds.time.values, times)
    _agree(e1, ds.e1.values, taus, ds.tau.values[:-1])


def test_same_seed_same_episode_and_one_compilation(noisy_env):
    actions = np.random.default_rng(0).uniform(-50, 50, (10, 2))

    def episode(seed):
        obs, _ = noisy_env.reset(seed=seed)
        out = [obs]
        for a in actions:
            out.append(noisy_env.step(a)[0])
        return np.stack(out)

    first, again, other = episode(7), episode(7), episode(8)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)  # the seed draws the noise and the losses
    assert noisy_env.built.scenario.sim.seed == 8
    assert noisy_env._program._cache_size() == 1  # a new seed compiles nothing


def test_unseeded_resets_follow_the_seeded_one(noisy_env):
    """reset() without a seed draws the next sim.seed from np_random: replayable from the
    seed of the reset before it; the first unseeded episode runs the scenario's own seed."""
    fresh = FormationEnv(px.load_scenario("paper-sine", NOISY), follower=3)
    assert fresh.reset()[1]["seed"] == 0  # the scenario's sim.seed
    noisy_env.reset(seed=3)
    a = [noisy_env.reset()[1]["seed"] for _ in range(2)]
    noisy_env.reset(seed=3)
    b = [noisy_env.reset()[1]["seed"] for _ in range(2)]
    assert a == b and len(set(a)) == 2


def test_passes_gymnasiums_env_checker(noisy_env):
    """Its only remarks: the observations are unbounded (theta is not wrapped, and a failed
    run's speed is past its guard), the action is in N m rather than normalised, and an env
    made without gymnasium.make has no spec to make others from."""
    expected = ("infinity", "symmetric and normalized", "not having a spec")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(noisy_env)
    remarks = [str(w.message) for w in caught if "WARN:" in str(w.message)]  # gymnasium's
    assert remarks and all(any(e in r for e in expected) for r in remarks), remarks


def test_a_guard_failure_terminates():
    scn = px.load_scenario("paper-sine", [*NOISY, "sim.max_speed=15"])
    env = FormationEnv(scn, follower=3)
    env.reset(seed=1)
    for k in range(1, 30):  # noqa: B007 (k is read after the loop)
        _, reward, terminated, truncated, info = env.step(np.array([5e3, 5e3]))
        np.testing.assert_array_equal(info["tau"], [1e3, 1e3])  # clipped to the bound
        if terminated:
            break
    assert terminated and not truncated and k < 10
    assert re.search(r"robot 3: .*speed", info["failure"] or ""), info["failure"]
    assert np.isfinite(reward) and reward < 0
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(2))
    assert env.reset(seed=1)[1]["failure"] is None


def test_reward_is_the_documented_cost(noisy_env):
    noisy_env.reset(seed=2)
    tau = np.array([3.0, -4.0])
    _, reward, *_, info = noisy_env.step(tau)
    cost = info["e1"] ** 2 + noisy_env.e2_weight * info["e2"] ** 2 + 1e-4 * 25.0
    assert reward == pytest.approx(-cost * 0.01, rel=1e-12)


@pytest.mark.parametrize(
    ("follower", "message"),
    [(99, "not a robot of this scenario; the followers are 1, 2, 3, 4"), (0, "the root leader")],
)
def test_a_follower_that_is_not_one_is_refused(follower, message):
    with pytest.raises(EnvError, match=message):
        FormationEnv(px.load_scenario("paper-sine", IDEAL), follower=follower)


def test_a_scenario_without_a_control_rate_needs_one():
    with pytest.raises(EnvError, match=r"set sim\.control_rate or pass control_rate="):
        FormationEnv(px.load_scenario("paper-sine", ["sim.t_final=1"]), follower=1)
    env = FormationEnv(px.load_scenario("paper-sine", ["sim.t_final=1"]), follower=1,
                       control_rate=50)  # fmt: skip
    assert env.period == 0.02 and len(env.times) == 51


def test_a_run_that_fails_at_t0_is_refused():
    scn = px.load_scenario("paper-sine", [*IDEAL, "sim.min_distance=5"])  # they start 4 m off
    with pytest.raises(px.ScenarioError, match="initial state violates a guard"):
        FormationEnv(scn, follower=1)


@pytest.mark.parametrize("action", [np.zeros(3), np.zeros((1, 2)), [np.nan, 0.0], "left"])
def test_a_bad_action_is_refused(noisy_env, action):
    noisy_env.reset(seed=0)
    with pytest.raises(EnvError, match="action"):
        noisy_env.step(action)


def test_step_before_reset_is_refused():
    env = FormationEnv(px.load_scenario("paper-sine", IDEAL), follower=2)
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(2))


def test_spaces_follow_the_motor_limit_and_the_documented_layout():
    scn = px.load_scenario("paper-sine", [*IDEAL, "actuators.torque_limit=40"])
    env = FormationEnv(scn, follower=4)
    assert env.action_space.shape == (2,) and np.all(env.action_space.high == 40.0)
    assert env.observation_space.shape == (len(OBSERVATION),)
    assert env.observation_space.dtype == np.float64
    default = FormationEnv(px.load_scenario("paper-sine", IDEAL), follower=4)
    assert np.all(default.action_space.high == 1000.0)


@pytest.mark.slow
def test_the_docs_example_runs():
    """Every code block of docs/env.md, in order, in one namespace (registration, spaces,
    rendering and the multi-agent env included)."""
    blocks = re.findall(r"```python\n(.*?)```", DOCS.read_text(), flags=re.S)
    assert len(blocks) >= 6
    namespace: dict = {"__name__": "__docs__"}
    for k, block in enumerate(blocks):
        try:
            exec(compile(block, f"docs/env.md block {k + 1}", "exec"), namespace)
        except Exception as exc:  # name the block that failed
            raise AssertionError(f"docs/env.md, code block {k + 1}: {exc!r}") from exc
    assert namespace["frame"].shape == (480, 480, 3)
    assert sorted(namespace["rewards"]) == ["follower_1", "follower_2", "follower_3", "follower_4"]
