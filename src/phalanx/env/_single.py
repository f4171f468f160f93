"""The Gymnasium environment: one follower's controller handed to an agent, the rest of the
formation as the scenario says, stepped at that follower's sampling instants (docs/env.md).

    env = FormationEnv(px.load_scenario("paper-sine"), follower=3, control_rate=100)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(np.array([1.0, -1.0]))  # [N m]

This is the sampled-data engine cut at one follower's samples (env/_cut.py), not a model of
its own: the same event table as `phalanx.simulate` and the same public step of phalanx.sim
(`sense`, `control`, `advance`) at each event. A policy that sends the follower's own
controller torques therefore reproduces `simulate` (tests/env/test_env.py).
"""

from __future__ import annotations

from typing import Any, TypedDict

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .._errors import EnvError
from .._simulation import build
from ..control._base import Measurement
from ..scenario._build import BuiltScenario
from ..scenario._schema import Scenario
from ._cut import N_OBS, Cut, Readout, episode_seed, sampled_scenario, slot_of, torque_followers
from ._render import RENDER_MODES, Renderer, check_render_mode, render_modes
from ._spaces import AgentSpaces, cost, weights
from ._spaces import torque_bound as bound_of


class StepInfo(TypedDict):
    """The `info` of `reset` and `step`: the truth at the observation's instant, which the
    observation (what the follower's sensors and network say) may differ from."""

    t: float  # [s] the sampling instant of the observation
    e1: float  # [m] l - l_d from the true poses
    e2: float  # [rad] psi - psi_d from the true poses, wrapped to (-pi, pi]
    tau: np.ndarray  # (2,) [N m] the torque held since the last observation (clipped action;
    # zeros at reset: no torque before the first sample)
    seed: int  # the episode's sim.seed (its sensor noise, packet loss, random draws)
    failure: str | None  # which guard failed, where and when (None: none has)


class FormationEnv(gym.Env[np.ndarray, np.ndarray]):
    """One follower of a scenario's formation, its wheel torques chosen by an agent.

    `scenario`: a Scenario (or a bundled name or file path); `follower`: the robot id of the
    follower the agent drives (a follower with wheel torques: not a kinematic plant; None: the
    first such follower). `control_rate` [Hz] sets sim.control_rate; without it the scenario
    must have one (the env steps at the sampling instants of a sampled-data loop,
    docs/hardware.md).

    Observation: float64 (12,), in the order and units of `OBSERVATION` (float64 because the
    engine computes in float64 and a policy that recomputes the controller from it must see
    the same numbers to reproduce `simulate`; cast it for a float32 network); unbounded, or
    with `bound_observations` its angles wrapped to [-pi, pi] and the rest clipped to finite
    bounds (docs/env.md). Action: float64 (2,) (tau_right, tau_left) [N m] in [-bound, bound],
    the bound the motors' torque limit ([actuators] torque_limit) or `torque_bound` or
    DEFAULT_TORQUE_BOUND; with `normalize_actions` an action in [-1, 1] is that fraction of
    the bound. A torque beyond the bound is clipped (as the motor would saturate), a wrong
    shape or a non-finite value is refused (EnvError). The torque is held until the next
    sample (zero-order hold).

    Reward of a step: -(e1^2 + e2_weight e2^2 + effort_weight |tau|^2) h, with the true e1 [m]
    and e2 [rad] at the new sample, tau the torque held over the step [N m] and h the control
    period [s]. `terminated`: a guard failed (sim.min_distance, max_speed, max_position, a
    non-finite state: the bodies stop there); `truncated`: the follower's last sampling
    instant within sim.t_final is reached. `info` is a StepInfo.

    `render_mode`: None, "rgb_array" (`render()` returns an (H, W, 3) uint8 frame of the
    fleet) or "human" (a window, drawn at every reset and step; refused without a display).
    """

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": 100}  # noqa: RUF012

    def __init__(
        self,
        scenario: Scenario | str,
        follower: int | None = None,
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
        if follower is None:
            followers = torque_followers(built)
            if not followers:
                raise EnvError(f"{self._scenario.name}: no follower has wheel torques to drive")
            follower = followers[0]
        self.follower = follower
        self.slot = slot_of(built, follower)
        bound = bound_of(built.loop, self.slot, torque_bound)  # [N m]
        self.torque_bound = bound
        self._spaces = AgentSpaces(bound, built.guards, normalize_actions=normalize_actions,
                                   bound_observations=bound_observations)  # fmt: skip
        self.action_space = self._spaces.action_space
        self.observation_space = self._spaces.observation_space
        self._cut = Cut(self._scenario, (self.slot,), (follower,), built)
        self.period = self._cut.period  # [s]
        # the modes this machine offers, at the rate of the samples (one frame per step)
        self.metadata = {"render_modes": render_modes(), "render_fps": 1.0 / self.period}
        self._renderer: Renderer | None = None
        if self.render_mode is not None:
            self._renderer = Renderer(built, (self.slot,), self.render_mode, 1.0 / self.period)
        self._last: Readout | None = None
        self._tau = np.zeros(2)
        self._k = 0
        self._done = False
        self._episodes = 0

    # ------------------------------------------------------------------------- public
    @property
    def built(self) -> BuiltScenario:
        """The engine objects of the current episode (its seed's build)."""
        return self._cut.built

    @property
    def times(self) -> np.ndarray:
        """[s] the follower's sampling instants: the time of each observation of an episode."""
        return self._cut.times.copy()

    @property
    def normalize_actions(self) -> bool:
        """An action is a fraction of the torque bound in [-1, 1] (False: a torque [N m])."""
        return self._spaces.normalize_actions

    @property
    def bound_observations(self) -> bool:
        """Observations are wrapped and clipped to finite bounds (False: unbounded)."""
        return self._spaces.bound_observations

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """The observation at the follower's first sampling instant.

        `seed` becomes the episode's sim.seed (0 <= seed < 2**63): the same seed gives the
        same episode bit for bit, and equals `simulate` of the scenario with that seed. With
        no seed, the first episode runs the scenario's own sim.seed and each later one a seed
        drawn from `np_random` (so a seeded reset fixes every episode after it). A seed other
        than the current episode's rebuilds the scenario (`phalanx.build`, about 0.1 s) but
        compiles nothing. `options` is not used."""
        super().reset(seed=seed)
        self._cut.rebuild(episode_seed(seed, self._episodes, self._scenario, self.np_random))
        out = self._cut.start()
        self._last, self._tau, self._k, self._done = out, np.zeros(2), 0, False
        self._episodes += 1
        if self._renderer is not None:
            self._renderer.reset()
            self._renderer.add(out.poses)
            if self.render_mode == "human":
                self.render()
        return self._spaces.observe(out.obs[0]), self._info(out, self._tau)

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold `action` (tau_right, tau_left) from this sample to the next; the observation
        there, the reward, terminated, truncated, info (see the class)."""
        if self._last is None or self._done:
            what = "before the first reset()" if self._last is None else "after the episode ended"
            raise gym.error.ResetNeeded(f"step() called {what}: call reset()")
        tau = self._spaces.torque(action)
        target = self._k + 1
        out = self._cut.step(target, tau[None])
        self._last, self._tau, self._k = out, tau, target
        e1, e2 = float(out.e1[0]), float(out.e2[0])
        terminated = out.failed
        truncated = target == len(self._cut.times) - 1 and not terminated
        self._done = terminated or truncated
        reward = -cost(e1, e2, tau, self.e2_weight, self.effort_weight) * self.period
        info = self._info(out, tau)
        if self._renderer is not None:
            self._renderer.add(out.poses)
            if self.render_mode == "human":
                self.render()
        return self._spaces.observe(out.obs[0]), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The fleet at the current sample: an (H, W, 3) uint8 frame ("rgb_array"), drawn in
        the window ("human", returns None), or None without a render mode."""
        if self._renderer is None:
            return None
        if self._last is None:
            raise gym.error.ResetNeeded("render() called before the first reset(): call reset()")
        t = float(self._cut.times[self._k])
        caption = f"t = {t:.2f} s    follower {self.follower}: e1 = {self._last.e1[0]:+.3f} m"
        if self.render_mode == "human":
            self._renderer.show(self._last.poses, caption)
            return None
        return self._renderer.frame(self._last.poses, caption)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()

    def controller_inputs(
        self, obs: np.ndarray, t: float | None = None
    ) -> tuple[Measurement, Array]:
        """An observation as a FollowerController's arguments `(m, received)`, so a policy can
        run a phalanx controller on it. `m.d` is the follower's sensor offset (a constant of
        its robot, not observed); `m.t` is `t` (None: the current observation's instant);
        `m.oracle` is None (no realisable controller reads the truth). float64 arrays. (With
        bound_observations, the controller sees the wrapped and clipped numbers.)"""
        obs = np.asarray(obs, dtype=np.float64)
        if obs.shape != (N_OBS,):
            raise EnvError(f"an observation has shape ({N_OBS},), got {obs.shape}")
        when = self._cut.times[self._k] if t is None else t
        return measurement_of(obs, self.built, self.slot, when)

    # ------------------------------------------------------------------------ private
    @property
    def _program(self) -> Any:
        """The compiled step (a new seed keeps it; tests count its compilations)."""
        return self._cut.program

    def _info(self, out: Readout, tau: np.ndarray) -> dict[str, Any]:
        """The StepInfo of the current observation (a plain dict, as gymnasium types it)."""
        return dict(
            StepInfo(
                t=float(self._cut.times[self._k]),
                e1=float(out.e1[0]),
                e2=float(out.e2[0]),
                tau=np.array(tau, dtype=np.float64),
                seed=self._cut.seed,
                failure=self._cut.failure_text() if out.failed else None,
            )
        )


def measurement_of(obs: np.ndarray, built: BuiltScenario, slot: int,
                   t: float) -> tuple[Measurement, Array]:  # fmt: skip
    """One observation (12,) as a FollowerController's `(m, received)`: float64 arrays."""
    with jax.enable_x64(True):
        x = jnp.asarray(obs)
        d = built.loop.sensor_offset[slot]
        m = Measurement(l=x[0], phi=x[1], theta=x[2], velocity=x[3:5], d=d, l_d=x[8],
                        psi_d=x[9], l_d_dot=x[10], psi_d_dot=x[11],
                        t=jnp.asarray(t, jnp.float64))  # fmt: skip
        return m, x[5:8]
