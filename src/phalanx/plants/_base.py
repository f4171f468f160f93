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

The closed loop talks to plants only through these methods, each for one robot (the loop vmaps
a group of robots of one plant). `stepping` says how the body moves between two instants:

    "rates"  `rates` is an ODE right-hand side, integrated by diffrax (every engine)
    "step"   plant.step(state, command, disturbance, dt) -> the state dt later, a pure JAX
             function (a discrete-time model); driven by the sampled-data engines only
    "host"   the body is stepped outside JAX (a physics engine): `host_world()` gives an object
             whose `step(states, commands, disturbances, dt)` moves the whole group on the host
             (numpy in and out); the sampled-data scan calls it back from its compiled step,
             or the host loop (sim/_host_loop.py) steps it between compiled calls

A stepped body is refused by the continuous engine (it needs `sim.control_rate`). The step seam
these plug into is sim/_step.py (sense, control, advance; docs/plugins.md).
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar, Literal

import equinox as eqx

from .._shapes import Vec2, Vec3


class Plant(eqx.Module):
    """Abstract base of a robot body (docs/plugins.md); leaves may carry a leading robot axis."""

    input: ClassVar[Literal["torque", "velocity"]]
    stepping: ClassVar[Literal["rates", "step", "host"]] = "rates"

    @abc.abstractmethod
    def initial_state(self, pose: Vec3, velocity: Vec2) -> Any:
        """The state at t = 0 from the scenario's initial pose and velocity."""

    @abc.abstractmethod
    def pose(self, state: Any) -> Vec3:
        """(x [m], y [m], theta [rad]) of the axle centre."""

    @abc.abstractmethod
    def velocity(self, state: Any, command: Vec2 | None) -> Vec2:
        """(v [m/s], omega [rad/s]); `command` is given to velocity plants only."""

    def rates(self, state: Any, command: Vec2, disturbance: Vec2) -> Any:
        """The time derivative of `state` under `command` and the wheel disturbance (a plant
        whose `stepping` is "rates" must define it)."""
        raise NotImplementedError(
            f"{type(self).__name__} is stepped ({type(self).stepping!r}): it has no ODE "
            "right-hand side; run it with sim.control_rate"
        )

    def step(self, state: Any, command: Vec2, disturbance: Vec2, dt: Any) -> Any:
        """The state `dt` later under `command` and `disturbance`, both held (a plant whose
        `stepping` is "step" must define it; pure JAX, so the sampled engine can scan it)."""
        raise NotImplementedError(f"{type(self).__name__} has no discrete step")

    def wheel_angles(self, state: Any) -> Vec2:
        """(right, left) wheel angles [rad] for the encoders, for a body that has wheels of its
        own (a physics engine's, which may slip). Without it, the encoders integrate the wheel
        speeds that rolling without slip gives from (v, omega)."""
        raise NotImplementedError(f"{type(self).__name__} has no wheels of its own")

    @classmethod
    def has_wheels(cls) -> bool:
        return cls.wheel_angles is not Plant.wheel_angles

    def host_world(self) -> Any:
        """For `stepping = "host"`: the host-side object that steps this group of bodies
        (`self` carries a leading robot axis). Its `step(states, commands, disturbances, dt)`
        takes numpy states (leading axis: the group), commands (G, 2) held over dt, the
        disturbance at each of `substeps(dt)` substeps (n, G, 2; phalanx's drivers hold it
        over dt too), and returns the states dt later; `substeps(dt) -> n`. The world may
        keep state between calls for speed, but its `step` must be a function of its inputs:
        the scan may call it again with the same ones."""
        raise NotImplementedError(f"{type(self).__name__} is not stepped on the host")
