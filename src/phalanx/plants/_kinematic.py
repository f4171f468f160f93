"""The kinematic unicycle, eq. (2) alone: the robot moves with the commanded (v, omega), within
its speed limits, as the robots of Robotarium and IR-SIM do. It has no dynamics, so it takes no
torque and no torque disturbance; its velocity is its controller's velocity command, saturated
to |v| <= v_max, |omega| <= w_max.

The limits are what makes the paper's virtual control usable as a command: alpha (eq. 15)
carries a factor l/d (10 for l_d = 3 m, d = 0.3 m), so the initial angle errors of paper-sine ask
for tens of rad/s, which the torque plant's slow k4 e4 loop never delivers but an unlimited
kinematic robot would (it leaves the max_speed guard within 10 ms).
"""

from __future__ import annotations

from typing import ClassVar, Literal

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array

from .._shapes import Vec3
from ..robots._kinematics import unicycle_rates
from ._base import Plant


class KinematicState(eqx.Module):
    pose: Vec3  # (x, y, theta)


class KinematicUnicycle(Plant):
    """(v, omega) in, eq. (2)."""

    input: ClassVar[Literal["torque", "velocity"]] = "velocity"
    v_max: Array  # [m/s]
    w_max: Array  # [rad/s]

    def _saturated(self, command):
        return jnp.stack(
            [
                jnp.clip(command[0], -self.v_max, self.v_max),
                jnp.clip(command[1], -self.w_max, self.w_max),
            ]
        )

    def initial_state(self, pose, velocity) -> KinematicState:
        return KinematicState(pose=pose)

    def pose(self, state: KinematicState):
        return state.pose

    def velocity(self, state: KinematicState, command):
        return self._saturated(command)

    def rates(self, state: KinematicState, command, disturbance) -> KinematicState:
        return KinematicState(pose=unicycle_rates(state.pose, self._saturated(command)))  # (2)
