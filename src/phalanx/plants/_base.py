"""The Plant seam: what the closed loop needs from a robot's body.

    plant.initial_state(pose, velocity) -> state (a pytree)
    plant.pose(state) -> (x, y, theta)             what the robot's own sensors report
    plant.velocity(state, command) -> (v, omega)
    plant.rates(state, command, disturbance) -> the state's time derivative

`input` says what the command is: "torque", the wheel torques (tau_right, tau_left) [N m] of
eq. (3), or "velocity", the body velocity (v, omega) [m/s, rad/s] applied as it is. A controller
drives a torque plant with its torques and a velocity plant with its `velocity_command`, a
function of its own state only (a strictly proper output, so the loop has no algebraic loop).
`disturbance` is the wheel torque disturbance tau_d of eq. (3), zero for a velocity plant.

The closed loop talks to plants only through these four methods, each for one robot (the loop
vmaps a group of robots of one plant). A plant integrated by its own engine, whose step is not
an ODE right-hand side, fits the same seam with a `step(state, command, dt)` in place of
`rates`, driven by the sampled-data loop (one integration chunk per control sample); the
continuous engine of sim/ needs `rates`.
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar, Literal

import equinox as eqx

from .._shapes import Vec2, Vec3


class Plant(eqx.Module):
    """Abstract base of a robot body (docs/plugins.md); leaves may carry a leading robot axis."""

    input: ClassVar[Literal["torque", "velocity"]]

    @abc.abstractmethod
    def initial_state(self, pose: Vec3, velocity: Vec2) -> Any:
        """The state at t = 0 from the scenario's initial pose and velocity."""

    @abc.abstractmethod
    def pose(self, state: Any) -> Vec3:
        """(x [m], y [m], theta [rad]) of the axle centre."""

    @abc.abstractmethod
    def velocity(self, state: Any, command: Vec2 | None) -> Vec2:
        """(v [m/s], omega [rad/s]); `command` is given to velocity plants only."""

    @abc.abstractmethod
    def rates(self, state: Any, command: Vec2, disturbance: Vec2) -> Any:
        """The time derivative of `state` under `command` and the wheel disturbance."""
