"""phalanx's own plant kinds (the robot bodies a scenario chooses with `plant = "..."`), how each
is built from its options and the robot's physical parameters (`robot_params`, `params`), and
their registration (phalanx/_registry.py), where a user's own kinds join them."""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from .. import _registry
from ..plants._kinematic import KinematicUnicycle
from ..plants._mujoco import MujocoUnicycle, ensure_mujoco
from ..plants._torque import TorqueUnicycle
from ..robots._dynamics import RobotParams
from ._kinds import PlantTable
from ._types import Positive, Speed, within


class TorquePlantSpec(PlantTable):
    """The paper's robot: eqs. (2)-(3) with the robot's physical parameters (the default)."""

    kind: Literal["torque"] = "torque"


class KinematicPlantSpec(PlantTable):
    """The kinematic unicycle, eq. (2): the robot moves with its controller's velocity command
    within its speed limits (no dynamics, no torque, no torque disturbance).

    Defaults v_max = 2 m/s, w_max = 4 rad/s: the speeds the paper's followers reach on the
    torque plant in the first 2 s of paper-sine (2-4 m/s, 1-7 rad/s), and the saturation of the
    kinematic baseline's command (scenario/_controllers.py)."""

    kind: Literal["kinematic"] = "kinematic"
    v_max: Speed = 2.0
    w_max: Speed = 4.0


class MujocoPlantSpec(PlantTable):
    """The paper's robot as a MuJoCo rigid body (plants/_mujoco.py, docs/mujoco.md): its
    wheels roll on a floor with Coulomb friction `friction`, so they may slip; the chassis,
    wheels, motors and caster carry the robot's physical parameters. Needs the optional
    mujoco package (pip install -e ".[mujoco]").

    Defaults: friction 1 (rubber on concrete; the paper's robot starts to slip above about
    18 N m of accelerating torque per wheel at 1), timestep 1 ms, integrator implicitfast
    (the torque plant's speeds within 0.3 % over 10 s; rk4: 0.01-0.02 %, at 3 times the
    cost)."""

    kind: Literal["mujoco"] = "mujoco"
    friction: Annotated[
        within(1e-6, 1e3, "", Positive),  # type: ignore[valid-type]
        Field(description="Coulomb friction coefficient of the wheels on the floor"),
    ] = 1.0
    timestep: Annotated[
        within(1e-6, 0.01, "s", Positive),  # type: ignore[valid-type]
        Field(description="MuJoCo's physics step [s] (contacts stay stable up to 10 ms)"),
    ] = 0.001
    integrator: Annotated[
        Literal["implicitfast", "euler", "rk4"], Field(description="MuJoCo's integrator")
    ] = "implicitfast"


def build_torque(spec: TorquePlantSpec, body) -> TorqueUnicycle:
    """`body`: the robot's physical parameters (scenario `robot_params` with its `params`)."""
    # numpy leaves for the eqx.Module's Array fields (jit turns them into jax arrays)
    return TorqueUnicycle(
        RobotParams(
            **{k: np.asarray(getattr(body, k), np.float64) for k in RobotParams.__annotations__}  # type: ignore[arg-type]
        )
    )


def build_kinematic(spec: KinematicPlantSpec, body) -> KinematicUnicycle:
    return KinematicUnicycle(
        v_max=np.asarray(spec.v_max, np.float64),  # type: ignore[arg-type]  # as build_torque
        w_max=np.asarray(spec.w_max, np.float64),  # type: ignore[arg-type]
    )


def build_mujoco(spec: MujocoPlantSpec, body) -> MujocoUnicycle:
    """As build_torque, with the contact and the integrator; an error if mujoco is missing."""
    ensure_mujoco()
    return MujocoUnicycle(
        params=build_torque(TorquePlantSpec(), body).params,
        friction=np.asarray(spec.friction, np.float64),  # type: ignore[arg-type]
        timestep=float(spec.timestep),
        integrator=spec.integrator,
    )


_registry.plants.register("torque", TorqueUnicycle, TorquePlantSpec, build_torque, "phalanx")
_registry.plants.register(
    "kinematic", KinematicUnicycle, KinematicPlantSpec, build_kinematic, "phalanx"
)
_registry.plants.register("mujoco", MujocoUnicycle, MujocoPlantSpec, build_mujoco, "phalanx")
