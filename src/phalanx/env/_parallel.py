"""The PettingZoo environment: every follower an agent, all stepped together at their common
sampling instants (docs/env.md, "Several agents").

    env = FormationParallelEnv(px.load_scenario("paper-sine"), control_rate=100)
    obs, infos = env.reset(seed=0)
    obs, rewards, terminations, truncations, infos = env.step(
        {agent: np.zeros(2) for agent in env.agents})

The same engine cut as FormationEnv (env/_cut.py) with several agents: at their sample k each
agent gets what `sense` gave its follower; `step` runs `control` and `advance` with every
agent's torque in place of its controller's, the events in between, and `sense` at sample
k + 1. Agents that send their own controllers' torques reproduce `phalanx.simulate`
(tests/env/test_parallel.py).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .._errors import EnvError
from .._simulation import build
from ..control._base import Measurement
from ..scenario._build import BuiltScenario
from ..scenario._schema import Scenario
from ._cut import N_OBS, Cut, Readout, episode_seed, sampled_scenario, slot_of, torque_followers
from ._render import RENDER_MODES, Renderer, check_render_mode, render_modes
from ._single import measurement_of
from ._spaces import AgentSpaces, cost, weights
from ._spaces import torque_bound as bound_of


def agent_name(follower: int) -> str:
    """The agent of robot id `follower`: "follower_3"."""
    return f"follower_{follower}"


class FormationParallelEnv(ParallelEnv[str, np.ndarray, np.ndarray]):
    """The followers of a scenario's formation, each one's wheel torques chosen by its own
    agent, all acting at once at their sampling instants (a PettingZoo ParallelEnv).

    `followers`: the robot ids the agents drive (None: every follower with wheel torques; any
    other follower stays on its own controller). They must share their sampling instants
    (sim.control_offsets 'aligned', the default): a parallel step acts for all at once.
    Agents are named "follower_<id>" (`possible_agents`, in the order of `followers`).

    Every agent's observation, action, reward and info are FormationEnv's for its follower
    (the same keywords: `control_rate`, `e2_weight`, `effort_weight`, `torque_bound`,
    `normalize_actions`, `bound_observations`, `render_mode`): its own observation (12,),
    its own torques (2,), its own formation errors in its reward. A guard failure anywhere
    stops the fleet and terminates every agent; the agents' last sampling instant within
    sim.t_final truncates every agent. Every live agent must act at every step (EnvError
    otherwise). `state()` is the fleet's true poses, (x, y, theta) of every robot.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 (PettingZoo's own layout)
        "name": "phalanx_formation_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": 100,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: Scenario | str,
        followers: tuple[int, ...] | list[int] | None = None,
        *,
        control_rate: float | None = None,
        e2_weight: float = 1.0,
        effort_weight: float = 1e-4,
        torque_bound: float | None = None,
        normalize_actions: bool = False,
        bound_observations: bool = False,
        render_mode: str | None = None,
    ) -> None:
        self.render_mode = check_render_mode(render_mode)
        self._scenario = sampled_scenario(scenario, control_rate)
        self.e2_weight, self.effort_weight = weights(e2_weight, effort_weight)
        built = build(self._scenario)
        ids = torque_followers(built) if followers is None else tuple(followers)
        if not ids:
            raise EnvError(f"{self._scenario.name}: no follower has wheel torques to drive")
        if len(set(ids)) != len(ids):
            raise EnvError(f"followers must be distinct robot ids, got {list(ids)}")
        self.followers = ids
        self.slots = tuple(slot_of(built, f) for f in ids)
        self.possible_agents = [agent_name(f) for f in ids]
        self.agents: list[str] = []
        self._spaces = {}
        for agent, slot in zip(self.possible_agents, self.slots, strict=True):
            bound = bound_of(built.loop, slot, torque_bound)  # [N m]
            self._spaces[agent] = AgentSpaces(bound, built.guards,
                                              normalize_actions=normalize_actions,
                                              bound_observations=bound_observations)  # fmt: skip
        self.observation_spaces = {a: s.observation_space for a, s in self._spaces.items()}
        self.action_spaces = {a: s.action_space for a, s in self._spaces.items()}
        self._cut = Cut(self._scenario, self.slots, ids, built)
        self.period = self._cut.period  # [s]
        self.metadata = {**type(self).metadata, "render_modes": render_modes(),
                         "render_fps": 1.0 / self.period}  # fmt: skip
        n = len(built.robot_ids)
        self.state_space = spaces.Box(-np.inf, np.inf, (n, 3), np.float64)
        self._renderer: Renderer | None = None
        if self.render_mode is not None:
            self._renderer = Renderer(built, self.slots, self.render_mode, 1.0 / self.period)
        self._rng = np.random.default_rng()
        self._last: Readout | None = None
        self._tau = np.zeros((len(ids), 2))
        self._k = 0
        self._episodes = 0

    # ------------------------------------------------------------------------- public
    def observation_space(self, agent: str) -> spaces.Box:
        """The agent's observation space (the same object at every call)."""
        return self._spaces[self._known(agent)].observation_space

    def action_space(self, agent: str) -> spaces.Box:
        """The agent's action space (the same object at every call)."""
        return self._spaces[self._known(agent)].action_space

    @property
    def built(self) -> BuiltScenario:
        """The engine objects of the current episode (its seed's build)."""
        return self._cut.built

    @property
    def times(self) -> np.ndarray:
        """[s] the agents' sampling instants: the time of each observation of an episode."""
        return self._cut.times.copy()

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Every agent's observation at the first sampling instant, and its info.

        `seed` becomes the episode's sim.seed, and seeds the draws of the seeds of the
        unseeded resets after it (as FormationEnv). `options` is not used."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._cut.rebuild(episode_seed(seed, self._episodes, self._scenario, self._rng))
        out = self._cut.start()
        self._last, self._tau, self._k = out, np.zeros_like(self._tau), 0
        self._episodes += 1
        self.agents = list(self.possible_agents)
        if self._renderer is not None:
            self._renderer.reset()
            self._renderer.add(out.poses)
            if self.render_mode == "human":
                self.render()
        return self._observations(out), self._infos(out)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Every agent's action (tau_right, tau_left) held from this sample to the next; each
        agent's observation there, reward, termination, truncation and info."""
        if self._last is None or not self.agents:
            what = "before the first reset()" if self._last is None else "after the episode ended"
            raise EnvError(f"step() called {what}: call reset()")
        if not isinstance(actions, dict):
            raise EnvError(f"actions is a dict of agent name -> action, got {actions!r}")
        unknown = sorted(set(actions) - set(self.agents), key=str)
        if unknown:
            raise EnvError(f"actions for {unknown}, which are not agents; the agents are "
                           f"{', '.join(self.agents)}")  # fmt: skip
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise EnvError(f"every agent acts at every step: no action for {', '.join(missing)}")
        tau = np.stack([self._spaces[a].torque(actions[a], f"the action of {a}")
                        for a in self.possible_agents])  # fmt: skip
        target = self._k + 1
        out = self._cut.step(target, tau)
        self._last, self._tau, self._k = out, tau, target
        terminated = out.failed
        truncated = target == len(self._cut.times) - 1 and not terminated
        w2, wu = self.e2_weight, self.effort_weight
        rewards = {
            a: -cost(float(out.e1[i]), float(out.e2[i]), tau[i], w2, wu) * self.period
            for i, a in enumerate(self.possible_agents)
        }
        obs, infos = self._observations(out), self._infos(out)
        terminations = dict.fromkeys(self.agents, terminated)
        truncations = dict.fromkeys(self.agents, truncated)
        if terminated or truncated:
            self.agents = []
        if self._renderer is not None:
            self._renderer.add(out.poses)
            if self.render_mode == "human":
                self.render()
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The fleet's true poses (N, 3): (x, y, theta) of every robot, robot-index order
        (`built.robot_ids`), at the current sample."""
        if self._last is None:
            raise EnvError("state() called before the first reset(): call reset()")
        return self._last.poses.copy()

    def render(self) -> np.ndarray | None:
        """The fleet at the current sample: an (H, W, 3) uint8 frame ("rgb_array"), drawn in
        the window ("human", returns None), or None without a render mode."""
        if self._renderer is None:
            return None
        if self._last is None:
            raise EnvError("render() called before the first reset(): call reset()")
        t = float(self._cut.times[self._k])
        worst = float(np.max(np.abs(self._last.e1)))
        caption = f"t = {t:.2f} s    {len(self.slots)} agents: max |e1| = {worst:.3f} m"
        if self.render_mode == "human":
            self._renderer.show(self._last.poses, caption)
            return None
        return self._renderer.frame(self._last.poses, caption)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()

    def controller_inputs(self, agent: str, obs: np.ndarray,
                          t: float | None = None) -> tuple[Measurement, Any]:  # fmt: skip
        """An agent's observation as its follower's controller's `(m, received)`, as
        FormationEnv.controller_inputs."""
        slot = self.slots[self.possible_agents.index(self._known(agent))]
        obs = np.asarray(obs, dtype=np.float64)
        if obs.shape != (N_OBS,):
            raise EnvError(f"an observation has shape ({N_OBS},), got {obs.shape}")
        when = self._cut.times[self._k] if t is None else t
        return measurement_of(obs, self.built, slot, when)

    # ------------------------------------------------------------------------ private
    def _known(self, agent: str) -> str:
        if agent not in self._spaces:
            raise EnvError(f"{agent!r} is not an agent; the agents are "
                           f"{', '.join(self.possible_agents)}")  # fmt: skip
        return agent

    def _observations(self, out: Readout) -> dict[str, np.ndarray]:
        return {
            a: self._spaces[a].observe(out.obs[i])
            for i, a in enumerate(self.possible_agents)
            if a in self.agents
        }

    def _infos(self, out: Readout) -> dict[str, dict[str, Any]]:
        failure = self._cut.failure_text() if out.failed else None
        t = float(self._cut.times[self._k])
        return {
            a: {"t": t, "e1": float(out.e1[i]), "e2": float(out.e2[i]),
                "tau": self._tau[i].copy(), "seed": self._cut.seed, "failure": failure}
            for i, a in enumerate(self.possible_agents)
            if a in self.agents
        }  # fmt: skip
