"""Robot models: unicycle kinematics (eq. 2) and torque-level dynamics (eq. 3)."""

from .dynamics import (
    RobotParams,
    coriolis_matrix,
    damping_matrix,
    input_matrix_B,
    mass_matrix,
    paper_robot_params,
    velocity_derivative,
)
from .kinematics import unicycle_rates

__all__ = [
    "RobotParams",
    "coriolis_matrix",
    "damping_matrix",
    "input_matrix_B",
    "mass_matrix",
    "paper_robot_params",
    "unicycle_rates",
    "velocity_derivative",
]
