"""The paper's robot: unicycle kinematics (eq. 2) driven by the torque-level dynamics (eq. 3),
M v' + C(v) v + D v + tau_d = tau, with its physical parameters (robots/_dynamics.py)."""

from __future__ import annotations

from typing import ClassVar, Literal

import equinox as eqx

from .._shapes import Vec2, Vec3
from ..robots._dynamics import RobotParams, velocity_derivative
from ..robots._kinematics import unicycle_rates
from ._base import Plant


class TorqueState(eqx.Module):
    pose: Vec3  # (x, y, theta)
    velocity: Vec2  # (v, omega)


class TorqueUnicycle(Plant):
    """Wheel torques in, eqs. (2)-(3)."""

    input: ClassVar[Literal["torque", "velocity"]] = "torque"
    params: RobotParams

    def initial_state(self, pose, velocity) -> TorqueState:
        return TorqueState(pose=pose, velocity=velocity)

    def pose(self, state: TorqueState):
        return state.pose

    def velocity(self, state: TorqueState, command=None):
        return state.velocity

    def rates(self, state: TorqueState, command, disturbance) -> TorqueState:
        return TorqueState(
            pose=unicycle_rates(state.pose, state.velocity),  # (2)
            velocity=velocity_derivative(self.params, state.velocity, command, disturbance),  # (3)
        )
