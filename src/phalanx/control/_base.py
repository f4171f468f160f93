"""The interface every follower controller implements (secure, baselines).

    controller.initial_state(m, received) -> state (a pytree)
    controller(state, m, received) -> (tau, state_dot, ControllerSignals)

`m` is what follower j measures about itself and its leader (plus its formation reference),
`received` is what its leader transmitted as received, possibly corrupted (eq. 5). Controller
states are integrated with the plant. `Measurement.oracle` carries the truth (plant parameters,
disturbance, clean leader data) for the ideal `exact-model` baseline only; a realisable controller
never reads it.
"""

from __future__ import annotations

import abc
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from .._shapes import Scalar, Vec2, Vec3
from ..robots._dynamics import RobotParams


class Oracle(NamedTuple):
    """Ground truth, available in simulation only."""

    params: RobotParams  # the follower's true physical parameters
    tau_d: Vec2  # (2,) the true disturbance torque now
    transmitted: Vec3  # (3,) the leader's true (theta, v, omega), before any attack


class Measurement(NamedTuple):
    """What follower j knows about itself, its sensor and its formation reference (shapes are
    one follower's, as its controller sees them: the loop vmaps over followers)."""

    l: Scalar  # eq. (1), measured by the sensor
    phi: Scalar  # eq. (1), measured by the sensor
    theta: Scalar  # own heading
    velocity: Vec2  # own (v, omega)
    d: Scalar  # sensor offset
    l_d: Scalar
    psi_d: Scalar
    l_d_dot: Scalar
    psi_d_dot: Scalar
    t: Scalar | float = 0.0
    oracle: Oracle | None = None


class ControllerSignals(NamedTuple):
    """Internal signals recorded in the result; NaN where a controller has no such signal
    (shapes are one follower's; the result stacks them over time and followers)."""

    e1: Scalar
    e2: Scalar
    e3: Scalar
    theta_r: Scalar
    a_hat: Vec2  # (2,)
    alpha: Vec2  # (2,)
    alpha_f: Vec2  # (2,)
    e4: Vec2  # (2,)
    rbf_out: Vec2  # (2,)
    W_norm: Vec2  # (2,)

    @classmethod
    def of(cls, e1: Scalar, e2: Scalar, **known: Array) -> ControllerSignals:
        """The signals a controller has (e1 and e2 at least); NaN for the rest."""
        scalars = ("e3", "theta_r")
        values = {k: jnp.full((), jnp.nan) if k in scalars else nan2() for k in cls._fields}
        unknown = set(known) - set(cls._fields)
        if unknown:
            raise TypeError(f"ControllerSignals has no field(s) {', '.join(sorted(unknown))}")
        return cls(**{**values, "e1": e1, "e2": e2, **known})


def nan2() -> Vec2:
    return jnp.full((2,), jnp.nan)


class FollowerController(eqx.Module):
    """Abstract base: one follower's controller; leaves may carry a leading follower axis."""

    @abc.abstractmethod
    def initial_state(self, m: Measurement, received: Vec3):
        """The controller state at t = 0."""

    @abc.abstractmethod
    def __call__(
        self, state, m: Measurement, received: Vec3
    ) -> tuple[Vec2, object, ControllerSignals]:
        """(torque (right, left), state time-derivative, recorded signals)."""

    def velocity_command(self, state) -> Vec2:
        """The (v [m/s], omega [rad/s]) command for a velocity-driven plant (`plant =
        "kinematic"`): a function of the controller's own state only, so that the velocity it
        sets is known before the measurement it is fed back through. A controller that only
        gives torques leaves this out, and a scenario that puts it on a velocity plant is
        refused."""
        raise NotImplementedError(f"{type(self).__name__} gives no velocity command")

    def sampled_update(self, state, state_dot, period: float | Array, exact_filters: bool):
        """The state one control period later with the measurement held, for sampled-data
        control (`sim.control_rate`, sim/_sampled.py): forward Euler, x + h x'. A controller
        whose state holds linear filters overrides it to integrate them exactly when
        `exact_filters` (control/_dsc.filter_step), which stays stable for any period."""
        return jax.tree.map(lambda x, dx: x + period * dx, state, state_dot)

    @classmethod
    def gives_velocity_command(cls) -> bool:
        return cls.velocity_command is not FollowerController.velocity_command
