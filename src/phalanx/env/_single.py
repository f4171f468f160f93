"""The Gymnasium environment: one follower's controller handed to an agent, the rest of the
formation as the scenario says, stepped at that follower's sampling instants (docs/env.md).

    env = FormationEnv(px.load_scenario("paper-sine"), follower=3, control_rate=100)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(np.array([1.0, -1.0]))  # [N m]

This is the sampled-data engine cut at one follower's samples, not a model of its own: the
same event table as `phalanx.simulate` (every follower's sampling instants, the output times,
the leaders' broadcasts) and the same public step of phalanx.sim (`sense`, `control`,
`advance`) at each event. At the agent's sample k the env returns what `sense` gave that
follower (its sensors, its network); `step` then runs `control` and `advance` with the
agent's torque in place of its controller's, and every event up to its sample k + 1 (the
other followers acting on their own controllers), then `sense` there. A policy that sends
the follower's own controller torques therefore reproduces `simulate` (tests/env/test_env.py).
Each step is one compiled call; the events between two samples of the agent are precomputed
on the host per step and padded to a fixed width with skipped events (with staggered phases
other followers' instants fall in between).
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple, TypedDict

import equinox as eqx
import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from jax import Array

from ._errors import PhalanxError, Problem, ScenarioError
from ._simulation import build
from .control._base import Measurement
from .formation._geometry import wrap_angle
from .scenario._build import BuiltScenario
from .scenario._load import load_scenario
from .scenario._schema import SEED_MAX, Scenario
from .sim import (
    ClosedLoop,
    Events,
    Guards,
    Hardware,
    Layout,
    Sensed,
    Stepping,
    StepState,
    advance,
    control,
    event,
    failed_at_start,
    failure_of,
    initial_state,
    run_event_table,
    sense,
    substeps,
)

OBSERVATION = (
    ("l", "m", "leader distance, measured (eq. 1)"),
    ("phi", "rad", "leader bearing, measured (eq. 1)"),
    ("theta", "rad", "own heading, measured"),
    ("v", "m/s", "own linear velocity, measured (encoders if it has them)"),
    ("omega", "rad/s", "own angular velocity, measured (encoders if it has them)"),
    ("leader_theta", "rad", "leader heading, as received (eq. 5)"),
    ("leader_v", "m/s", "leader linear velocity, as received"),
    ("leader_omega", "rad/s", "leader angular velocity, as received"),
    ("l_d", "m", "desired distance"),
    ("psi_d", "rad", "desired angle"),
    ("l_d_dot", "m/s", "its rate"),
    ("psi_d_dot", "rad/s", "its rate"),
)
"""(name, unit, meaning) of each entry of an observation, in order."""

DEFAULT_TORQUE_BOUND = 1000.0
"""[N m] the action bound of a follower whose motors have no torque limit: above anything the
paper's controller asks of the paper's robot (peak about 275 N m in paper-sine at 100 Hz)."""

_N_OBS = len(OBSERVATION)


class EnvError(PhalanxError, ValueError):
    """An environment that cannot be made as asked, or an action it cannot take."""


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


_Indices = Array | np.ndarray  # numpy when made on the host, jax arrays in the compiled step


class _Model(eqx.Module):
    """The arguments of the compiled step: one build's engine objects and the agent's event
    schedule. A new seed changes their values, not their shapes, so it compiles nothing."""

    loop: ClosedLoop
    hardware: Hardware
    guards: Guards
    events: tuple  # the table's columns as `_padded` gives them (time, step, control, ...)
    samples: _Indices  # (K,) event index of each sampling instant of the agent's follower
    between: _Indices  # (K, W) the events after sample k - 1 and before sample k (row 0:
    # from t = 0), padded with any valid index
    live: _Indices  # (K, W) bool: a real event (False: padding, skipped)


class _State(NamedTuple):
    """What the env holds between calls: the engine's carry just after `sense` at the agent's
    sample, and what that `sense` gave (the measurement its action answers)."""

    carry: StepState
    sensed: Sensed


def _schedule(events: Events, slot: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(samples, between, live) of `_Model` for follower `slot`: the event index ranges
    worked out on the host, so that the compiled step has a fixed shape."""
    samples = np.nonzero(events.control[:, slot])[0]
    starts = np.concatenate([[0], samples[:-1] + 1])
    counts = samples - starts
    width = np.arange(int(counts.max(initial=0)))
    live = width[None, :] < counts[:, None]
    between = np.where(live, starts[:, None] + width[None, :], samples[:, None])
    return samples, between, live


def _readout(sensed: Sensed, failed: Array, slot: int) -> Array:
    """(observation (12,), true e1, true e2, failed) in one vector: one transfer per step.
    e1 and e2 are those `simulate` records (phalanx.sim.record_of)."""
    m, got = sensed.measurement, sensed.received[slot]
    geom = sensed.truth.geometry
    e1 = geom.l[slot] - m.l_d[slot]
    e2 = wrap_angle(geom.psi[slot] - m.psi_d[slot])
    own = jnp.stack([m.l[slot], m.phi[slot], m.theta[slot], *m.velocity[slot]])
    ref = jnp.stack([m.l_d[slot], m.psi_d[slot], m.l_d_dot[slot], m.psi_d_dot[slot]])
    return jnp.concatenate([own, got, ref, jnp.stack([e1, e2, failed.astype(e1.dtype)])])


class _Static(NamedTuple):
    """What the compiled step is specialised to (a change compiles it anew)."""

    model: Any  # the non-array part of `_Model` (eqx.partition)
    model_layout: Layout
    state_layout: Layout
    settings: Stepping
    n_sub: int
    slot: int

    def fits(self, model: Any, dynamic: Any, settings: Stepping, n_sub: int) -> bool:
        """The step compiled for this takes the model (static part, arrays) given."""
        return (
            (self.settings, self.n_sub) == (settings, n_sub)
            and self.model_layout.matches(dynamic)
            and _same(model, self.model)
        )


def _advance(static: _Static, model_buffers, state_buffers, target: Array, action: Array):
    """Sample `target - 1` -> sample `target` of the agent's follower (target 0: t = 0 -> its
    first sample, no action): `control` and `advance` with `action` in place of its
    controller's torque, every event in between (`event`, the other followers on their
    controllers), `sense` at the target. The engine's own public step, so that the env is
    `simulate` cut at these samples."""
    model: _Model = eqx.combine(static.model_layout.unpack(model_buffers), static.model)
    state: _State = static.state_layout.unpack(state_buffers)
    loop, hw, guards = model.loop, model.hardware, model.guards
    settings, n_sub, slot = static.settings, static.n_sub, static.slot

    def row(k):
        return tuple(column[k] for column in model.events)

    n_f = len(loop.followers)
    agent = (jnp.arange(n_f) == slot, jnp.zeros((n_f, 2)).at[slot].set(action))

    def act_now(carry):
        ev = row(model.samples[jnp.maximum(target - 1, 0)])
        carry = control(loop, hw, settings, carry, ev, state.sensed, agent)[0]
        return advance(loop, hw, settings, n_sub, carry, ev)

    carry = jax.lax.cond(target > 0, act_now, lambda c: c, state.carry)

    def one(carry, k_live):
        k, live = k_live
        run = lambda c: event(loop, hw, guards, settings, n_sub, c, row(k))[0]  # noqa: E731
        return jax.lax.cond(live, run, lambda c: c, carry), None

    carry, _ = jax.lax.scan(one, carry, (model.between[target], model.live[target]))
    carry, sensed = sense(loop, hw, guards, carry, row(model.samples[target]))
    new = static.state_layout.pack(_State(carry, sensed))
    return new, _readout(sensed, carry.failed, slot)


_initial_state = eqx.filter_jit(initial_state)


class FormationEnv(gym.Env[np.ndarray, np.ndarray]):
    """One follower of a scenario's formation, its wheel torques chosen by an agent.

    `scenario`: a Scenario (or a bundled name or file path); `follower`: the robot id of the
    follower the agent drives (a follower with wheel torques: not a kinematic plant).
    `control_rate` [Hz] sets sim.control_rate; without it the scenario must have one (the env
    steps at the sampling instants of a sampled-data loop, docs/hardware.md).

    Observation: float64 (12,), in the order and units of `OBSERVATION` (float64 because the
    engine computes in float64 and a policy that recomputes the controller from it must see
    the same numbers to reproduce `simulate`; cast it for a float32 network). Action: float64
    (2,) (tau_right, tau_left) [N m] in [-bound, bound], the bound the motors' torque limit
    ([actuators] torque_limit) or `torque_bound` or DEFAULT_TORQUE_BOUND; a torque beyond it
    is clipped (as the motor would saturate), a wrong shape or a non-finite value is refused
    (EnvError). The torque is held until the next sample (zero-order hold).

    Reward of a step: -(e1^2 + e2_weight e2^2 + effort_weight |tau|^2) h, with the true e1 [m]
    and e2 [rad] at the new sample, tau the torque held over the step and h the control
    period [s]. `terminated`: a guard failed (sim.min_distance, max_speed, max_position, a
    non-finite state: the bodies stop there); `truncated`: the follower's last sampling
    instant within sim.t_final is reached. `info` is a StepInfo.
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (gymnasium's own layout)

    def __init__(
        self,
        scenario: Scenario | str,
        follower: int,
        *,
        control_rate: float | None = None,
        e2_weight: float = 1.0,
        effort_weight: float = 1e-4,
        torque_bound: float | None = None,
    ) -> None:
        self._scenario = _sampled_scenario(scenario, control_rate)
        for name, w in (("e2_weight", e2_weight), ("effort_weight", effort_weight)):
            if not (np.isfinite(w) and w >= 0.0):
                raise EnvError(f"{name} must be a finite number >= 0, got {w!r}")
        self.e2_weight, self.effort_weight = float(e2_weight), float(effort_weight)
        built = build(self._scenario)
        self.follower = follower
        self.slot = _slot_of(built, follower)
        self.torque_bound = _torque_bound(built.loop, self.slot, torque_bound)  # [N m]
        assert built.hardware is not None  # the scenario has a control rate
        self.period = float(built.hardware.period)  # [s]
        self._static: _Static | None = None
        self._program: Any = None
        self._built: BuiltScenario | None = None
        self._sensed0: Any = None
        with jax.enable_x64(True):
            self._install(built, self._scenario.sim.seed)
        bound = self.torque_bound
        self.action_space = spaces.Box(-bound, bound, (2,), np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, (_N_OBS,), np.float64)
        self._state: tuple[Array, ...] | None = None  # the packed _State
        self._k = 0
        self._done = False
        self._episodes = 0

    # ------------------------------------------------------------------------- public
    @property
    def built(self) -> BuiltScenario:
        """The engine objects of the current episode (its seed's build)."""
        assert self._built is not None  # set in __init__
        return self._built

    @property
    def times(self) -> np.ndarray:
        """[s] the follower's sampling instants: the time of each observation of an episode."""
        return self._times.copy()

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
        episode_seed = self._episode_seed(seed)
        with jax.enable_x64(True):
            if episode_seed != self._seed:
                self._install(build(self._scenario.replace([f"sim.seed={episode_seed}"])),
                              episode_seed)  # fmt: skip
            state, out = self._program(self._model, self._state0, 0, np.zeros(2))
            out = np.asarray(jax.device_get(out))
        self._state, self._k, self._done = state, 0, False
        self._episodes += 1
        return out[:_N_OBS].copy(), self._info(out, np.zeros(2))

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold `action` (tau_right, tau_left) [N m] from this sample to the next; the
        observation there, the reward, terminated, truncated, info (see the class)."""
        if self._state is None or self._done:
            what = "before the first reset()" if self._state is None else "after the episode ended"
            raise gym.error.ResetNeeded(f"step() called {what}: call reset()")
        tau = self._checked(action)
        target = self._k + 1
        with jax.enable_x64(True):
            self._state, out = self._program(self._model, self._state, target, tau)
            out = np.asarray(jax.device_get(out))
        self._k = target
        e1, e2 = float(out[_N_OBS]), float(out[_N_OBS + 1])
        terminated = bool(out[_N_OBS + 2] > 0.0)
        truncated = target == len(self._times) - 1 and not terminated
        self._done = terminated or truncated
        cost = e1**2 + self.e2_weight * e2**2 + self.effort_weight * float(tau @ tau)
        info = self._info(out, tau)
        return out[:_N_OBS].copy(), -cost * self.period, terminated, truncated, info

    def controller_inputs(
        self, obs: np.ndarray, t: float | None = None
    ) -> tuple[Measurement, Array]:
        """An observation as a FollowerController's arguments `(m, received)`, so a policy can
        run a phalanx controller on it. `m.d` is the follower's sensor offset (a constant of
        its robot, not observed); `m.t` is `t` (None: the current observation's instant);
        `m.oracle` is None (no realisable controller reads the truth). float64 arrays."""
        obs = np.asarray(obs, dtype=np.float64)
        if obs.shape != (_N_OBS,):
            raise EnvError(f"an observation has shape ({_N_OBS},), got {obs.shape}")
        when = self._times[self._k] if t is None else t
        with jax.enable_x64(True):
            x = jnp.asarray(obs)
            d = self.built.loop.sensor_offset[self.slot]
            m = Measurement(l=x[0], phi=x[1], theta=x[2], velocity=x[3:5], d=d, l_d=x[8],
                            psi_d=x[9], l_d_dot=x[10], psi_d_dot=x[11],
                            t=jnp.asarray(when, jnp.float64))  # fmt: skip
            return m, x[5:8]

    # ------------------------------------------------------------------------ private
    def _install(self, built: BuiltScenario, seed: int) -> None:
        """Make `built` the current episode's model: its event schedule, its first carry, and
        the compiled step (kept while the engine's structure is unchanged: a new seed)."""
        _refuse_failed_start(built, self._scenario)
        assert built.hardware is not None and built.sampled is not None  # a control rate
        hw, sampled = built.hardware, built.sampled
        settings = sampled.stepping
        events = _run_events(built)
        model = self._model_of(built, events)
        n_sub = substeps(events, sampled, built.loop)
        dynamic, static_model = eqx.partition(model, eqx.is_array)
        carry = _initial_state(built.loop, hw, built.y0)
        old = self._static
        if old is None or not old.fits(static_model, dynamic, settings, n_sub):
            # what `sense` gives, as zeros: the input of the first call, which does not act
            ev0 = tuple(jnp.asarray(column[0]) for column in model.events)
            shapes = eqx.filter_eval_shape(sense, built.loop, hw, built.guards, carry, ev0)[1]
            self._sensed0 = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
            state0 = _State(carry, self._sensed0)
            old = _Static(static_model, Layout(dynamic), Layout(state0), settings, n_sub,
                          self.slot)  # fmt: skip
            self._static, self._program = old, jax.jit(functools.partial(_advance, old))
        state0 = _State(carry, self._sensed0)
        assert old.state_layout.matches(state0)  # the carry follows from the model's structure
        self._model = old.model_layout.pack(dynamic)
        self._state0 = old.state_layout.pack(state0)
        self._times = events.time[np.asarray(model.samples)]
        self._built, self._seed = built, seed

    def _model_of(self, built: BuiltScenario, events: Events) -> _Model:
        """The compiled step's arguments for `built`: its engine objects, its event table and
        the follower's schedule in it."""
        assert built.hardware is not None
        samples, between, live = _schedule(events, self.slot)
        if len(samples) < 2:
            raise EnvError(
                f"sim.t_final = {built.t_final:g} s holds {len(samples)} sampling instant(s) of "
                f"follower {self.follower}: an episode needs at least two"
            )
        columns = (events.time, events.step, events.control, events.broadcast, events.period,
                   events.number)  # fmt: skip
        return _Model(built.loop, built.hardware, built.guards, columns, samples, between, live)

    def _episode_seed(self, seed: int | None) -> int:
        if seed is not None:
            if not 0 <= int(seed) <= SEED_MAX:
                raise EnvError(f"seed must be in [0, 2**63 - 1], got {seed}")
            return int(seed)
        if self._episodes == 0:
            return self._scenario.sim.seed
        return int(self.np_random.integers(0, SEED_MAX, endpoint=True))

    def _checked(self, action) -> np.ndarray:
        """The action as float64 (2,), clipped to the action space; EnvError if it is not one."""
        try:
            tau = np.array(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise EnvError(f"an action is (tau_right, tau_left) [N m], got {action!r}") from None
        if tau.shape != (2,):
            raise EnvError(
                f"an action is (tau_right, tau_left) [N m] of shape (2,), got shape {tau.shape}"
            )
        if not np.all(np.isfinite(tau)):
            raise EnvError(f"an action must be finite, got {tau}")
        return np.clip(tau, -self.torque_bound, self.torque_bound)

    def _info(self, out: np.ndarray, tau: np.ndarray) -> dict[str, Any]:
        """The StepInfo of the current observation (a plain dict, as gymnasium types it)."""
        failure = None
        if out[_N_OBS + 2] > 0.0:
            failure = self._failure_text()
        return dict(
            StepInfo(
                t=float(self._times[self._k]),
                e1=float(out[_N_OBS]),
                e2=float(out[_N_OBS + 1]),
                tau=np.array(tau, dtype=np.float64),
                seed=self._seed,
                failure=failure,
            )
        )

    def _failure_text(self) -> str:
        built = self.built
        assert self._state is not None and self._static is not None
        with jax.enable_x64(True):
            carry = self._static.state_layout.unpack(self._state).carry
            return failure_of(built.loop, carry, built.guards).message(built.robot_ids)


def _sampled_scenario(scenario: Scenario | str, control_rate: float | None) -> Scenario:
    """The scenario with its control rate: `control_rate` if given, else its own; refused
    without either (the env steps at sampling instants; a continuous controller has none)."""
    scn = load_scenario(scenario) if isinstance(scenario, str) else scenario
    if not isinstance(scn, Scenario):
        raise EnvError(f"scenario must be a phalanx Scenario or a scenario name, got {scn!r}")
    if control_rate is not None:
        return scn.replace([f"sim.control_rate={float(control_rate)!r}"])
    if scn.sim.control_rate is None:
        raise EnvError(
            f"{scn.name}: the environment steps at the follower's sampling instants, and this "
            "scenario has a continuous controller: set sim.control_rate or pass control_rate="
        )
    return scn


def _run_events(built: BuiltScenario) -> Events:
    """The run's event table exactly as `integrate_sampled` makes it: the same instants give
    the same plant steps, so the env is `simulate` and not an approximation of it (the
    reproduction test fails if the two tables part)."""
    assert built.hardware is not None and built.sampled is not None
    return run_event_table(built.loop, built.hardware, built.t_final, built.sample_rate)


def _refuse_failed_start(built: BuiltScenario, scenario: Scenario) -> None:
    """ScenarioError if the initial state already violates a guard (`simulate` would stop at
    t = 0; an episode could not start)."""
    at_start = failed_at_start(built.loop, built.y0, built.guards)
    if at_start is not None:
        assert at_start.failure is not None  # a trajectory that failed at start says why
        why = at_start.failure.message(built.robot_ids)
        raise ScenarioError(
            scenario._source, [Problem("", f"the initial state violates a guard: {why}")]
        )


def _slot_of(built: BuiltScenario, follower: int) -> int:
    """The follower slot of robot id `follower`; EnvError if it is not a follower with wheel
    torques."""
    ids = built.follower_ids
    if follower not in ids:
        root = built.robot_ids[built.loop.root]
        what = "the root leader" if follower == root else "not a robot of this scenario"
        raise EnvError(
            f"follower {follower!r} is {what}; the followers are {', '.join(map(str, ids))}"
        )
    slot = ids.index(follower)
    if not built.loop.torque_input()[slot]:
        raise EnvError(
            f"follower {follower} has a velocity plant (kinematic): it takes no wheel torques"
        )
    return slot


def _torque_bound(loop: ClosedLoop, slot: int, given: float | None) -> float:
    """The action bound [N m]: `given`, else the motor's limit, else DEFAULT_TORQUE_BOUND."""
    if given is not None:
        if not (np.isfinite(given) and given > 0.0):
            raise EnvError(f"torque_bound must be a finite number > 0, got {given!r}")
        return float(given)
    if loop.actuators is not None:
        limit = float(loop.actuators.torque_limit[slot])
        if np.isfinite(limit):
            return limit
    return DEFAULT_TORQUE_BOUND


def _same(a, b) -> bool:
    """Two static parts of `_Model` are equal (the compiled step fits both)."""
    try:
        return eqx.tree_equal(a, b) is True
    except Exception:  # a leaf without a plain equality: compile anew to be safe
        return False
