"""FormationEnv in the Gymnasium toolchain: registered as phalanx/Formation-v0 (after `import
gymnasium; import phalanx`), passing gymnasium's checker with every warning an error, frames
as uint8 arrays, actions in [-1, 1] scaled to the torque bound, bounded observations, and the
wrapper stack of Stable-Baselines3-style code stepping it (a vector env, statistics, limits,
normalisation) with no change."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import phalanx as px
from phalanx.env import FORMATION_ID, FRAME_SIZE, EnvError, FormationEnv, observation_bounds
from phalanx.env._spaces import AgentSpaces

from .test_env import NOISY

SCN = px.load_scenario("paper-sine", NOISY)  # the structure test_env's noisy env compiled


@pytest.fixture
def headless(monkeypatch):
    """No display, whatever the machine running the tests has."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


@pytest.fixture
def made(headless):
    env = gym.make(FORMATION_ID, scenario=SCN, follower=3)
    yield env
    env.close()


def test_import_gymnasium_then_phalanx_registers_the_id_cheaply():
    """In a fresh process: `import gymnasium as gym; import phalanx` registers the id, and
    imports nothing heavy (no JAX); phalanx alone imports no gymnasium. (gym.make of the id is
    gymnasium's, through its entry point: the tests below.)"""
    code = """
        import sys
        import phalanx
        assert "gymnasium" not in sys.modules and "jax" not in sys.modules
        del sys.modules["phalanx"]
        import gymnasium as gym
        import phalanx
        assert "jax" not in sys.modules, "registering imported JAX"
        spec = gym.spec("phalanx/Formation-v0")
        print(spec.entry_point, spec.max_episode_steps)
    """
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                         text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split() == ["phalanx.env:FormationEnv", "None"]


def test_the_registered_spec(made):
    spec = gym.spec(FORMATION_ID)
    assert spec.entry_point == "phalanx.env:FormationEnv"
    assert spec.max_episode_steps is None  # the env truncates itself at sim.t_final
    assert spec.kwargs == {"normalize_actions": True, "bound_observations": True}
    env = made.unwrapped
    assert isinstance(env, FormationEnv) and env.spec is not None
    assert env.follower == 3 and gym.make(FORMATION_ID, scenario=SCN).unwrapped.follower == 1
    assert env.normalize_actions and env.bound_observations
    assert np.all(made.action_space.high == 1.0) and np.all(made.action_space.low == -1.0)
    assert np.all(np.isfinite(made.observation_space.high))
    # a keyword to gym.make overrides the id's defaults; max_episode_steps cuts an episode short
    raw = gym.make(FORMATION_ID, scenario=SCN, follower=3, normalize_actions=False,
                   max_episode_steps=5)  # fmt: skip
    assert np.all(raw.action_space.high == 1000.0)
    raw.reset(seed=0)
    ends = [raw.step(np.zeros(2))[3] for _ in range(5)]
    assert ends == [False] * 4 + [True]


def test_gymnasiums_checker_passes_without_a_warning(made):
    """check_env of the made env (spec, render modes re-made from it, bounded spaces): any
    warning, gymnasium's or another's, fails it."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(made.unwrapped)


def test_the_checker_would_warn_of_the_physical_spaces(headless):
    """The same check of FormationEnv's own defaults (N m, unbounded) warns: the strict test
    above can fail."""
    env = FormationEnv(SCN, follower=3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    text = " ".join(str(w.message) for w in caught)
    assert "infinity" in text and "symmetric and normalized" in text


def test_normalized_actions_scale_to_the_torque_bound():
    scaled = FormationEnv(SCN, follower=3, normalize_actions=True, torque_bound=40.0)
    physical = FormationEnv(SCN, follower=3, torque_bound=40.0)
    scaled.reset(seed=4)
    physical.reset(seed=4)
    for a in ([0.5, -1.0], [2.0, 0.25], [-0.1, 0.0]):
        obs_s, r_s, *_, info_s = scaled.step(np.array(a))
        obs_p, r_p, *_, info_p = physical.step(40.0 * np.array(a))
        np.testing.assert_array_equal(info_s["tau"], info_p["tau"])
        np.testing.assert_array_equal(obs_s, obs_p)
        assert r_s == r_p
    assert list(info_s["tau"]) == [-4.0, 0.0]
    with pytest.raises(EnvError, match=r"in \[-1, 1\] of shape \(2,\)"):
        scaled.step(np.zeros(3))


def test_bounded_observations_wrap_angles_and_clip():
    guards = px.build(SCN).guards
    _, high = observation_bounds(guards)
    assert high[0] == pytest.approx(2 * np.sqrt(2) * 1e5) and high[3] == 50.0
    spaces = AgentSpaces(10.0, guards, normalize_actions=False, bound_observations=True)
    raw = np.array([-1.0, 3 * np.pi, 7.0, 1e3, -60.0, -np.pi, np.nan, np.inf, 4.0, 0.5, 0, 0])
    obs = spaces.observe(raw)
    assert obs in spaces.observation_space
    np.testing.assert_allclose(obs[:6], [0.0, np.pi, 7.0 - 2 * np.pi, 50.0, -50.0, np.pi])
    assert list(obs[6:10]) == [0.0, 50.0, 4.0, 0.5]
    assert np.isnan(raw[6])  # the engine's numbers are left alone


def test_rgb_array_frames_show_the_fleet():
    env = FormationEnv(SCN, follower=3, render_mode="rgb_array")
    assert env.render_mode == "rgb_array" and "rgb_array" in env.metadata["render_modes"]
    assert env.metadata["render_fps"] == pytest.approx(100.0)  # one frame per sample
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (FRAME_SIZE[1], FRAME_SIZE[0], 3) and first.dtype == np.uint8
    for _ in range(25):
        env.step(np.array([300.0, 300.0]))
    later = env.render()
    for frame in (first, later):
        assert _pixels(frame, (214, 39, 40)).size  # the root leader, red
        assert _pixels(frame, (31, 119, 180)).size  # the other followers, blue
    # the agent's robot (orange) drove off: its pixels moved
    moved = _pixels(later, (255, 127, 14)).mean(axis=0) - _pixels(first, (255, 127, 14)).mean(0)
    assert np.hypot(*moved) > 3.0, moved
    assert FormationEnv(SCN, follower=3).render() is None  # no render mode, no frame


def _pixels(frame: np.ndarray, colour: tuple[int, int, int]) -> np.ndarray:
    """(row, column) of the pixels of `colour` (matplotlib's tab: colours) in `frame`."""
    return np.argwhere(np.all(np.abs(frame.astype(int) - colour) <= 2, axis=-1))


def test_human_rendering_is_refused_without_a_display(headless):
    with pytest.raises(EnvError, match="no display here"):
        FormationEnv(SCN, follower=3, render_mode="human")
    with pytest.raises(EnvError, match="no display here"):
        gym.make(FORMATION_ID, scenario=SCN, follower=3, render_mode="human")
    env = FormationEnv(SCN, follower=3)
    assert env.metadata["render_modes"] == ["rgb_array"]  # what check_env re-makes


def test_human_rendering_needs_an_interactive_backend(monkeypatch):
    """A display but matplotlib's Agg backend (as in these tests): refused, not a blank
    window."""
    import matplotlib.pyplot as plt

    monkeypatch.setenv("DISPLAY", ":99")
    previous = plt.get_backend()
    plt.switch_backend("agg")
    try:
        with pytest.raises(EnvError, match="interactive matplotlib backend"):
            FormationEnv(SCN, follower=3, render_mode="human")
    finally:
        plt.switch_backend(previous)


def test_a_bad_render_mode_or_scenario_is_refused():
    with pytest.raises(EnvError, match="render_mode must be None, 'rgb_array' or 'human'"):
        FormationEnv(SCN, follower=3, render_mode="ansi")
    with pytest.raises(EnvError, match="scenario must be a phalanx Scenario"):
        FormationEnv(42)  # type: ignore[arg-type]


def test_the_wrapper_stack_of_sb3_style_code_runs(headless):
    """What make_vec_env, Monitor and VecNormalize do, with gymnasium's own wrappers: a
    vector env of two made envs (one cut by a TimeLimit), episode statistics, flattened and
    normalised observations, actions clipped: 300 steps of a random policy, autoresets and
    all, with episode returns that add up."""

    def make(limit: int | None):
        def thunk():
            env = gym.make(FORMATION_ID, scenario=SCN, follower=3, max_episode_steps=limit)
            env = gym.wrappers.FlattenObservation(env)
            env = gym.wrappers.ClipAction(env)
            return gym.wrappers.RecordEpisodeStatistics(env)

        return thunk

    envs = gym.vector.SyncVectorEnv([make(None), make(12)])
    envs = gym.wrappers.vector.NormalizeObservation(envs)
    rng = np.random.default_rng(0)
    obs, _ = envs.reset(seed=[1, 2])
    returns, lengths, running = [[], []], [[], []], np.zeros(2)
    done_last = np.zeros(2, bool)
    for _ in range(300):
        actions = rng.uniform(-1.5, 1.5, (2, 2))  # beyond [-1, 1]: ClipAction's work
        obs, rewards, terminated, truncated, infos = envs.step(actions)
        assert obs.shape == (2, 12) and np.all(np.isfinite(obs))
        running += np.where(done_last, 0.0, rewards)  # next-step autoreset: a reset's 0
        done = terminated | truncated
        for i in np.nonzero(done)[0]:
            assert infos["_episode"][i]
            returns[i].append(infos["episode"]["r"][i])
            lengths[i].append(infos["episode"]["l"][i])
            assert infos["episode"]["r"][i] == pytest.approx(running[i], rel=1e-6)
            running[i] = 0.0
        done_last = done
    assert set(lengths[0]) == {30} and len(lengths[0]) >= 9  # sim.t_final = 0.3 s at 100 Hz
    assert set(lengths[1]) == {12} and len(lengths[1]) >= 20  # the TimeLimit
    assert all(r < 0 for r in returns[0] + returns[1])
    assert abs(float(np.mean(obs))) < 5.0  # normalised
    envs.close()
