"""The sampled-data engine cut at the sampling instants of some followers (the agents), the
one engine behind both environments (FormationEnv: one agent; FormationParallelEnv: several).

At an agents' sample k an episode holds what `sense` gave there; `Cut.step` runs `control` and
`advance` with the agents' torques in place of their controllers', then every event up to
sample k + 1 (the other followers acting on their own controllers), then `sense` there. The
same event table as `phalanx.simulate` and the same public step of phalanx.sim, so agents that
send their own controllers' torques reproduce `simulate`. Each step is one compiled call; the
events between two samples are worked out on the host and padded to a fixed width with skipped
events (with staggered phases other followers' instants fall in between).
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .._errors import EnvError, Problem, ScenarioError
from .._simulation import build
from ..formation._geometry import wrap_angle
from ..scenario._build import BuiltScenario
from ..scenario._load import load_scenario
from ..scenario._schema import SEED_MAX, Scenario
from ..sim import (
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

N_OBS = 12  # entries of one agent's observation (OBSERVATION)
_ROW = N_OBS + 2  # an agent's row of the readout: its observation, then the true e1 and e2

_Indices = Array | np.ndarray  # numpy when made on the host, jax arrays in the compiled step


class _Model(eqx.Module):
    """The arguments of the compiled step: one build's engine objects and the agents' event
    schedule. A new seed changes their values, not their shapes, so it compiles nothing."""

    loop: ClosedLoop
    hardware: Hardware
    guards: Guards
    events: tuple  # the table's columns (time, step, control, broadcast, period, number)
    samples: _Indices  # (K,) event index of each sampling instant of the agents
    between: _Indices  # (K, W) the events after sample k - 1 and before sample k (row 0:
    # from t = 0), padded with any valid index
    live: _Indices  # (K, W) bool: a real event (False: padding, skipped)


class _State(NamedTuple):
    """What an episode holds between calls: the engine's carry just after `sense` at the
    agents' sample, and what that `sense` gave (the measurement their actions answer)."""

    carry: StepState
    sensed: Sensed


class Readout(NamedTuple):
    """What one compiled call returns, on the host: the agents' observations and their true
    errors at the new sample (as `simulate` records them), whether a guard failed, and every
    robot's true pose (for rendering)."""

    obs: np.ndarray  # (n, 12) float64, in the order of OBSERVATION, one row per agent
    e1: np.ndarray  # (n,) [m]
    e2: np.ndarray  # (n,) [rad], wrapped to (-pi, pi]
    failed: bool
    poses: np.ndarray  # (N, 3) (x, y, theta) of every robot, robot-index order


def _schedule(events: Events, slots: tuple[int, ...]) -> tuple[np.ndarray, ...]:
    """(samples, between, live) of `_Model` for the agents' follower slots (which sample at the
    same instants): the event index ranges worked out on the host, so that the compiled step
    has a fixed shape."""
    samples = np.nonzero(events.control[:, slots[0]])[0]
    starts = np.concatenate([[0], samples[:-1] + 1])
    counts = samples - starts
    width = np.arange(int(counts.max(initial=0)))
    live = width[None, :] < counts[:, None]
    between = np.where(live, starts[:, None] + width[None, :], samples[:, None])
    return samples, between, live


def _readout(sensed: Sensed, failed: Array, slots: tuple[int, ...]) -> Array:
    """The agents' rows (observation, true e1, true e2), the failed flag and the true poses in
    one vector: one transfer per step. e1 and e2 are those `simulate` records (record_of)."""
    idx = np.asarray(slots)
    m, got = sensed.measurement, sensed.received[idx]
    geom = sensed.truth.geometry
    e1 = geom.l[idx] - m.l_d[idx]
    e2 = wrap_angle(geom.psi[idx] - m.psi_d[idx])
    own = jnp.stack([m.l[idx], m.phi[idx], m.theta[idx]], axis=1)
    ref = jnp.stack([m.l_d[idx], m.psi_d[idx], m.l_d_dot[idx], m.psi_d_dot[idx]], axis=1)
    rows = jnp.concatenate([own, m.velocity[idx], got, ref, e1[:, None], e2[:, None]], axis=1)
    flag = failed.astype(e1.dtype)[None]
    return jnp.concatenate([rows.ravel(), flag, sensed.truth.poses.ravel()])


class _Static(NamedTuple):
    """What the compiled step is specialised to (a change compiles it anew)."""

    model: Any  # the non-array part of `_Model` (eqx.partition)
    model_layout: Layout
    state_layout: Layout
    settings: Stepping
    n_sub: int
    slots: tuple[int, ...]

    def fits(self, model: Any, dynamic: Any, settings: Stepping, n_sub: int,
             slots: tuple[int, ...]) -> bool:  # fmt: skip
        """The step compiled for this takes the model (static part, arrays) given."""
        return (
            (self.settings, self.n_sub, self.slots) == (settings, n_sub, slots)
            and self.model_layout.matches(dynamic)
            and _same(model, self.model)
        )


def _advance(static: _Static, model_buffers, state_buffers, target: Array, action: Array):
    """The agents' sample `target - 1` -> sample `target` (target 0: t = 0 -> their first
    sample, no action): `control` and `advance` with `action` (n, 2) in place of the agents'
    controllers' torques, every event in between (`event`, the other followers on their
    controllers), `sense` at the target. The engine's own public step, so that an episode is
    `simulate` cut at these samples."""
    model: _Model = eqx.combine(static.model_layout.unpack(model_buffers), static.model)
    state: _State = static.state_layout.unpack(state_buffers)
    loop, hw, guards = model.loop, model.hardware, model.guards
    settings, n_sub, slots = static.settings, static.n_sub, static.slots

    def row(k):
        return tuple(column[k] for column in model.events)

    n_f = len(loop.followers)
    idx = np.asarray(slots)
    agents = (np.isin(np.arange(n_f), idx), jnp.zeros((n_f, 2)).at[idx].set(action))

    def act_now(carry):
        ev = row(model.samples[jnp.maximum(target - 1, 0)])
        carry = control(loop, hw, settings, carry, ev, state.sensed, agents)[0]
        return advance(loop, hw, settings, n_sub, carry, ev)

    carry = jax.lax.cond(target > 0, act_now, lambda c: c, state.carry)

    def one(carry, k_live):
        k, live = k_live
        run = lambda c: event(loop, hw, guards, settings, n_sub, c, row(k))[0]  # noqa: E731
        return jax.lax.cond(live, run, lambda c: c, carry), None

    carry, _ = jax.lax.scan(one, carry, (model.between[target], model.live[target]))
    carry, sensed = sense(loop, hw, guards, carry, row(model.samples[target]))
    new = static.state_layout.pack(_State(carry, sensed))
    return new, _readout(sensed, carry.failed, slots)


class _Program(NamedTuple):
    static: _Static
    call: Any  # the jitted step
    sensed0: Any  # what `sense` gives, as zeros: the input of the first call (which does not act)


# The compiled steps of this process, most recently used last: a second env of the same
# scenario (gymnasium's vector envs, check_env's re-made envs) compiles nothing.
_PROGRAMS: list[_Program] = []
_PROGRAMS_KEPT = 8

_initial_state = eqx.filter_jit(initial_state)


def _program_for(static_model, dynamic, settings: Stepping, n_sub: int,
                 slots: tuple[int, ...], carry: StepState, make_sensed0) -> _Program:  # fmt: skip
    """The compiled step of this structure: one already made, else a new one."""
    for k, entry in enumerate(_PROGRAMS):
        if entry.static.fits(static_model, dynamic, settings, n_sub, slots):
            _PROGRAMS.append(_PROGRAMS.pop(k))
            return entry
    sensed0 = make_sensed0()
    state_layout = Layout(_State(carry, sensed0))
    static = _Static(static_model, Layout(dynamic), state_layout, settings, n_sub, slots)
    entry = _Program(static, jax.jit(functools.partial(_advance, static)), sensed0)
    _PROGRAMS.append(entry)
    del _PROGRAMS[:-_PROGRAMS_KEPT]
    return entry


class Cut:
    """One scenario's engine cut at the sampling instants of the follower slots `slots` (robot
    ids `ids`, for messages): `start()` an episode, `step(torques)` it, and a rebuild per seed
    (`install`) that compiles nothing. Values are float64 numpy on the host."""

    def __init__(self, scenario: Scenario, slots: tuple[int, ...], ids: tuple[int, ...],
                 built: BuiltScenario) -> None:  # fmt: skip
        self.scenario, self.slots, self.ids = scenario, slots, ids
        assert built.hardware is not None  # the scenario has a control rate
        self.period = float(built.hardware.period)  # [s]
        self._program: _Program | None = None
        self._state: tuple[Array, ...] | None = None
        with jax.enable_x64(True):
            self.install(built, scenario.sim.seed)

    @property
    def program(self) -> Any:
        """The jitted step (shared with every Cut of the same structure in this process)."""
        assert self._program is not None  # set in __init__
        return self._program.call

    def install(self, built: BuiltScenario, seed: int) -> None:
        """Make `built` the current episode's model: its event schedule, its first carry, and
        the compiled step (kept while the engine's structure is unchanged: a new seed)."""
        _refuse_failed_start(built, self.scenario)
        assert built.hardware is not None and built.sampled is not None  # a control rate
        hw = built.hardware
        # the run's event table exactly as `integrate_sampled` makes it: the same instants give
        # the same plant steps (the reproduction tests fail if the two tables part)
        events = run_event_table(built.loop, hw, built.t_final, built.sample_rate)
        model = self._model_of(built, events)
        n_sub = substeps(events, built.sampled, built.loop)
        dynamic, static_model = eqx.partition(model, eqx.is_array)
        carry = _initial_state(built.loop, hw, built.y0)

        def sensed0():  # what `sense` gives, as zeros
            ev0 = tuple(jnp.asarray(column[0]) for column in model.events)
            shapes = eqx.filter_eval_shape(sense, built.loop, hw, built.guards, carry, ev0)[1]
            return jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)

        program = _program_for(static_model, dynamic, built.sampled.stepping, n_sub,
                               self.slots, carry, sensed0)  # fmt: skip
        state0 = _State(carry, program.sensed0)
        assert program.static.state_layout.matches(state0)  # follows from the model's structure
        self._model = program.static.model_layout.pack(dynamic)
        self._state0 = program.static.state_layout.pack(state0)
        self.times = events.time[np.asarray(model.samples)]  # [s] the agents' sampling instants
        self.built, self.seed, self._program = built, seed, program

    def rebuild(self, seed: int) -> None:
        """The episode's scenario with sim.seed = `seed` (a build, no compilation)."""
        if seed != self.seed:
            with jax.enable_x64(True):
                self.install(build(self.scenario.replace([f"sim.seed={seed}"])), seed)

    def start(self) -> Readout:
        """A new episode of the current build: the readout at the agents' first sample."""
        return self._call(0, np.zeros((len(self.slots), 2)))

    def step(self, target: int, torques: np.ndarray) -> Readout:
        """Hold `torques` (n, 2) [N m] from sample `target - 1` to sample `target`."""
        return self._call(target, torques)

    def failure_text(self) -> str:
        """Which guard failed, where and when (in the current episode, which has failed)."""
        assert self._state is not None and self._program is not None
        built = self.built
        with jax.enable_x64(True):
            carry = self._program.static.state_layout.unpack(self._state).carry
            return failure_of(built.loop, carry, built.guards).message(built.robot_ids)

    def _call(self, target: int, torques: np.ndarray) -> Readout:
        state = self._state0 if target == 0 else self._state
        with jax.enable_x64(True):
            self._state, out = self.program(self._model, state, target, torques)
            out = np.asarray(jax.device_get(out))
        n = len(self.slots)
        rows = out[: n * _ROW].reshape(n, _ROW)
        poses = out[n * _ROW + 1 :].reshape(-1, 3)
        return Readout(rows[:, :N_OBS].copy(), rows[:, N_OBS].copy(), rows[:, N_OBS + 1].copy(),
                       bool(out[n * _ROW] > 0.0), poses.copy())  # fmt: skip

    def _model_of(self, built: BuiltScenario, events: Events) -> _Model:
        """The compiled step's arguments for `built`: its engine objects, its event table and
        the agents' schedule in it."""
        assert built.hardware is not None
        control_ = events.control[:, np.asarray(self.slots)]
        apart = np.nonzero(np.any(control_ != control_[:, :1], axis=0))[0]
        if len(apart):
            raise EnvError(
                f"followers {self.ids[0]} and {self.ids[int(apart[0])]} sample at different "
                "instants (sim.control_offsets): agents that act together need the same "
                "sampling instants; set sim.control_offsets='aligned' or drive one follower "
                "with FormationEnv"
            )
        samples, between, live = _schedule(events, self.slots)
        if len(samples) < 2:
            who = "follower" if len(self.ids) == 1 else "followers"
            raise EnvError(
                f"sim.t_final = {built.t_final:g} s holds {len(samples)} sampling instant(s) of "
                f"{who} {', '.join(map(str, self.ids))}: an episode needs at least two"
            )
        columns = (events.time, events.step, events.control, events.broadcast, events.period,
                   events.number)  # fmt: skip
        return _Model(built.loop, built.hardware, built.guards, columns, samples, between, live)


def episode_seed(seed: int | None, episodes: int, scenario: Scenario, rng) -> int:
    """The sim.seed of the next episode: `seed` if given (checked), else the scenario's own for
    the first episode and a draw from `rng` (the env's np_random) for each later one."""
    if seed is not None:
        if not 0 <= int(seed) <= SEED_MAX:
            raise EnvError(f"seed must be in [0, 2**63 - 1], got {seed}")
        return int(seed)
    if episodes == 0:
        return scenario.sim.seed
    return int(rng.integers(0, SEED_MAX, endpoint=True))


def sampled_scenario(scenario: Scenario | str, control_rate: float | None) -> Scenario:
    """The scenario with its control rate: `control_rate` if given, else its own; refused
    without either (the env steps at sampling instants; a continuous controller has none)."""
    if not isinstance(scenario, Scenario | str):
        raise EnvError(
            f"scenario must be a phalanx Scenario or a scenario name or file, got {scenario!r}"
        )
    scn = load_scenario(scenario) if isinstance(scenario, str) else scenario
    if control_rate is not None:
        try:
            rate = float(control_rate)
        except (TypeError, ValueError):
            raise EnvError(f"control_rate is a rate in Hz, got {control_rate!r}") from None
        return scn.replace([f"sim.control_rate={rate!r}"])
    if scn.sim.control_rate is None:
        raise EnvError(
            f"{scn.name}: the environment steps at the followers' sampling instants, and this "
            "scenario has a continuous controller: set sim.control_rate or pass control_rate="
        )
    return scn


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


def slot_of(built: BuiltScenario, follower: int) -> int:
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


def torque_followers(built: BuiltScenario) -> tuple[int, ...]:
    """The robot ids of the followers with wheel torques (those an agent can drive)."""
    torque = np.asarray(built.loop.torque_input())
    return tuple(rid for rid, t in zip(built.follower_ids, torque, strict=True) if t)


def _same(a, b) -> bool:
    """Two static parts of `_Model` are equal (the compiled step fits both)."""
    try:
        return eqx.tree_equal(a, b) is True
    except Exception:  # a leaf without a plain equality: compile anew to be safe
        return False
