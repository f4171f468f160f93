"""One agent's observation and action spaces, as both environments give them: physical (the
engine's numbers: N m, unbounded observations) or for learning libraries (actions in [-1, 1]
scaled to the torque bound, observations wrapped and clipped to finite bounds)."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from .._errors import EnvError
from ..sim import ClosedLoop, Guards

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

_ANGLES = [1, 2, 5, 9]  # phi, theta, leader_theta, psi_d: wrapped to [-pi, pi]
_LENGTHS = [0, 8]  # l, l_d: [0, 2 sqrt(2) max_position]
_RATES = [3, 4, 6, 7, 10, 11]  # velocities and rates: [-max_speed, max_speed]


def observation_bounds(guards: Guards) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of a bounded observation, from the run's guards: a length within the
    farthest two followers can be inside the position guard (|x|, |y| <= sim.max_position),
    a speed or rate within the speed guard (sim.max_speed, in m/s and rad/s alike)."""
    reach = 2.0 * np.sqrt(2.0) * float(np.max(guards.max_position))
    speed = float(np.max(guards.max_speed))
    low, high = np.empty(len(OBSERVATION)), np.empty(len(OBSERVATION))
    low[_ANGLES], high[_ANGLES] = -np.pi, np.pi
    low[_LENGTHS], high[_LENGTHS] = 0.0, reach
    low[_RATES], high[_RATES] = -speed, speed
    return low, high


class AgentSpaces:
    """One agent's spaces and the conversions between them and the engine's numbers.

    `bound` [N m]: the torque bound. `normalize_actions`: an action in [-1, 1] is that
    fraction of the bound (else an action is the torque itself, in [-bound, bound]).
    `bound_observations`: an observation has its angles wrapped to [-pi, pi] and every other
    entry clipped to `observation_bounds` (else the engine's numbers, unbounded)."""

    def __init__(self, bound: float, guards: Guards, *, normalize_actions: bool,
                 bound_observations: bool) -> None:  # fmt: skip
        self.bound = bound
        self.normalize_actions = bool(normalize_actions)
        self.bound_observations = bool(bound_observations)
        high = 1.0 if self.normalize_actions else bound
        self.action_space = spaces.Box(-high, high, (2,), np.float64)
        if self.bound_observations:
            self.low, self.high = observation_bounds(guards)
        else:
            self.low = np.full(len(OBSERVATION), -np.inf)
            self.high = np.full(len(OBSERVATION), np.inf)
        self.observation_space = spaces.Box(self.low, self.high, dtype=np.float64)

    def observe(self, raw: np.ndarray) -> np.ndarray:
        """The observation of the engine's numbers `raw` (12,): as they are, or bounded (a
        non-finite entry, which only a failed run has, reads as 0 there)."""
        if not self.bound_observations:
            return raw.copy()
        obs = raw.copy()
        obs[_ANGLES] = np.pi - np.mod(np.pi - obs[_ANGLES], 2.0 * np.pi)  # (-pi, pi]
        obs = np.nan_to_num(obs, nan=0.0, posinf=np.inf, neginf=-np.inf)
        return np.clip(obs, self.low, self.high)

    def torque(self, action, who: str = "an action") -> np.ndarray:
        """The torque (tau_right, tau_left) [N m] of `action`, float64 (2,) clipped to the
        bound; EnvError if it is not an action."""
        unit = "in [-1, 1]" if self.normalize_actions else "[N m]"
        try:
            a = np.array(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise EnvError(f"{who} is (tau_right, tau_left) {unit}, got {action!r}") from None
        if a.shape != (2,):
            raise EnvError(
                f"{who} is (tau_right, tau_left) {unit} of shape (2,), got shape {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise EnvError(f"{who} must be finite, got {a}")
        if self.normalize_actions:
            return np.clip(a, -1.0, 1.0) * self.bound
        return np.clip(a, -self.bound, self.bound)


def torque_bound(loop: ClosedLoop, slot: int, given: float | None) -> float:
    """The action bound [N m]: `given`, else the motor's limit, else DEFAULT_TORQUE_BOUND."""
    if given is not None:
        try:
            ok = np.isfinite(given) and given > 0.0
        except TypeError:
            ok = False
        if not ok:
            raise EnvError(f"torque_bound must be a finite number > 0, got {given!r}")
        return float(given)
    if loop.actuators is not None:
        limit = float(loop.actuators.torque_limit[slot])
        if np.isfinite(limit):
            return limit
    return DEFAULT_TORQUE_BOUND


def weights(e2_weight: float, effort_weight: float) -> tuple[float, float]:
    """The reward's weights, checked: finite numbers >= 0."""
    for name, w in (("e2_weight", e2_weight), ("effort_weight", effort_weight)):
        try:
            ok = bool(np.isfinite(w) and w >= 0.0)
        except TypeError:
            ok = False
        if not ok:
            raise EnvError(f"{name} must be a finite number >= 0, got {w!r}")
    return float(e2_weight), float(effort_weight)


def cost(e1: float, e2: float, tau: np.ndarray, e2_weight: float, effort_weight: float) -> float:
    """The cost rate of a step: e1^2 + e2_weight e2^2 + effort_weight |tau|^2."""
    return e1**2 + e2_weight * e2**2 + effort_weight * float(tau @ tau)
