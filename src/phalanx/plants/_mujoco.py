"""The paper's robot as a MuJoCo body: eqs. (2)-(3) replaced by rigid bodies, wheel contacts with
Coulomb friction, motors and a caster, stepped by MuJoCo on the host (docs/mujoco.md).

The model (`fleet_mjcf`) carries the parameters of eq. (3) so that, while the wheels roll
without slipping, its planar motion is eqs. (2)-(3):

- chassis: a free body whose frame origin is the wheel-axle centre (x forward, z up), mass m_b,
  its centre of mass c ahead of the origin, inertia J_c about the vertical through it; its roll
  and pitch inertias are those of a box of that mass with a square footprint of the same yaw
  inertia (side s = sqrt(6 J_c / m_b)) and height r: they do not enter eqs. (2)-(3);
- wheels: hinges about the body y axis at y = -R (right) and +R (left), mass m_w at the hinge,
  spin inertia J_w, diametral inertia J_m / 2 each. That makes the yaw inertia about the axle
  centre m_b c^2 + J_c + 2 m_w R^2 + 2 (J_m / 2) = J of eq. (3), J_m entering once as printed.
  J_m as the hinge's armature, as first suggested in issue 24, would instead add to the spin
  inertia (m1 and m2 would change as J_w does) and leave J without it: it is the wrong place.
  A body's principal inertias must satisfy the triangle inequality, and the paper's wheel has
  J_w = 0.005 > 2 (J_m / 2) = 0.0025, which no rigid wheel has; so the wheel body carries the
  largest spin inertia its diametral inertia admits (min(J_w, J_m), a thin disc) and the hinge
  armature the rest, J_w - min(J_w, J_m) (a rotor geared to the wheel). Both enter the
  Lagrangian as J_w phi'^2 / 2, so m1 and m2 are those of eq. (3);
- the collision shape of a wheel is a sphere of radius r about its hinge: one contact point
  under the hinge, as the model's rolling point (a cylinder would touch along a line and
  scrub when the robot turns, a torque eq. (3) does not have). A cylinder is drawn for the eye;
- viscous damping d1 (right), d2 (left) as the hinges' damping: D v of eq. (3) is d phi' per
  wheel; motors with gear 1 and no limit on each hinge;
- a passive caster: a frictionless sphere (condim 1) under the chassis's front edge, at
  x = c + s / 2, so that the chassis stays level; it carries m_b g c / (c + s / 2) of the weight
  (75 N of the paper's robot's 314 N, the wheels 120 N each). A second one at the rear edge
  stands r / 20 above the floor: it touches only when the chassis tips back, which it does
  when the wheel torques' reaction on the chassis, tau_r + tau_l, exceeds the weight's moment
  m_b g c about the axle (88 N m for the paper's robot): the rear caster stops that wheelie
  at about 0.74 degrees. Touching the floor too, it would take the wheels' load (a four-point
  support shares the load by the contacts' softness: 48 N per wheel, 218 N on the casters);
- contacts: explicit pairs floor-wheel with the robot's Coulomb friction (so MuJoCo's rule of
  combining two geoms' friction by their maximum plays no part) and floor-caster without
  friction; robots do not collide with each other (the paper's robots do not either).

Signs: the command is (tau_right, tau_left); eq. (3) has tau_d on the left-hand side,
M v' + C v + D v + tau_d = tau (robots/_dynamics.velocity_derivative subtracts it), so each
wheel motor gets tau - tau_d.

`mujoco` is an optional dependency (`pip install -e ".[mujoco]"`): it is imported inside the
functions that need it, never by `import phalanx`.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Mapping
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax import Array

from .._errors import PhalanxError
from .._shapes import Vec2, Vec3
from ..robots._dynamics import RobotParams
from ._base import Plant

if TYPE_CHECKING:
    import mujoco

Integrator = Literal["euler", "implicitfast", "rk4"]
INTEGRATORS: tuple[str, ...] = ("euler", "implicitfast", "rk4")
_MJCF_INTEGRATOR = {"euler": "Euler", "implicitfast": "implicitfast", "rk4": "RK4"}

NQ = 9  # per robot: free joint (3 position + 4 quaternion), right and left wheel hinges
NV = 8  # per robot: free joint (3 linear, world frame; 3 angular, body frame), two hinges

# Solver settings of every model (docs/mujoco.md, "Contacts"): elliptic friction cones with
# impratio 10 make friction stiff against the normal force, as a no-slip wheel needs (a
# pyramidal cone at impratio 1 let the paper's robot sink through the floor at friction 10);
# the Newton solver converges in one or two iterations on these small problems.
SOLVER_OPTIONS: Mapping[str, str] = MappingProxyType(
    dict(cone="elliptic", impratio="10", solver="Newton", iterations="50")
)
SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)  # MuJoCo's default impedance, written out
GRAVITY = 9.81


def contact_timeconst(timestep: float) -> float:
    """The contacts' time constant (solref[0]): the stiffest MuJoCo keeps stable, 2 steps.

    MuJoCo's default, 20 ms, lets a wheel creep: the soft friction constraint slips in
    proportion to the force it carries (1-2 % of the speed here), and the rest penetration
    (~0.3 mm) is as large as the model's other errors."""
    return 2.0 * timestep


def rest_penetration(timestep: float) -> float:
    """How far a body resting on one soft contact sinks into the floor [m].

    At rest MuJoCo's contact force f satisfies R f = a_ref with R = (1 - d)/d A_ii and
    a_ref = -k x, k = d / (d_max tc)^2 (solref (tc, 1)), so x = g (1 - d) (d_max tc / d)^2
    with d = SOLIMP[0] for a small x. The robots start that deep (within ~20 %: the load per
    contact differs from one point mass), so that their wheels carry their weight from the
    first physics step instead of spinning free in it."""
    d, d_max = SOLIMP[0], SOLIMP[1]
    return GRAVITY * (1.0 - d) * (d_max * contact_timeconst(timestep) / d) ** 2


class MujocoMissing(PhalanxError):
    """The `mujoco` package (or an OpenGL backend for rendering) is not installed."""


def _mujoco():
    """The mujoco module, or a one-line phalanx error saying how to install it.

    On a machine without a display (no DISPLAY or WAYLAND_DISPLAY) and MUJOCO_GL unset, sets
    MUJOCO_GL=egl before mujoco's first import (mujoco reads it then): offscreen rendering
    without a window system; GLFW, mujoco's default, needs one."""
    if "mujoco" not in sys.modules and not (
        os.environ.get("MUJOCO_GL")
        or os.environ.get("DISPLAY")
        or os.environ.get("WAYLAND_DISPLAY")
    ):
        os.environ["MUJOCO_GL"] = "egl"
    try:
        import mujoco
    except ImportError:
        raise MujocoMissing(
            'the mujoco plant needs the mujoco package: pip install -e ".[mujoco]"'
        ) from None
    except RuntimeError as e:  # mujoco refuses a MUJOCO_GL it does not know, at import
        raise MujocoMissing(
            f"mujoco could not start ({e}): set MUJOCO_GL to egl or osmesa, or unset it"
        ) from None
    return mujoco


def ensure_mujoco() -> None:
    """A MujocoMissing error (one line: how to install it) if mujoco cannot be imported."""
    _mujoco()


# --- the model ---------------------------------------------------------------------------------


def _leaf(params: RobotParams, name: str) -> np.ndarray:
    return np.atleast_1d(np.asarray(getattr(params, name), np.float64))


def _g(x: float) -> str:
    return repr(float(x))


def robot_geometry(params: RobotParams) -> dict[str, np.ndarray]:
    """The MJCF quantities derived from the paper's parameters, each of shape (G,)."""
    p = {k: _leaf(params, k) for k in RobotParams.__annotations__}
    side = np.sqrt(6.0 * p["J_c"] / p["m_b"])  # square footprint with yaw inertia J_c
    height = p["r"]
    roll_pitch = p["m_b"] * (side**2 + height**2) / 12.0
    # the thin-disc limit of a diametral J_m / 2 (at least 1e-9 J_w, as the diametral below)
    spin_body = np.minimum(p["J_w"], np.maximum(p["J_m"], 1e-9 * p["J_w"]))
    return dict(
        **p,
        side=side,
        height=height,
        chassis_roll=roll_pitch,
        chassis_pitch=roll_pitch,
        # a body needs positive inertias: J_m = 0 (allowed) becomes 1e-9 J_w
        wheel_diametral=np.maximum(p["J_m"], 1e-9 * p["J_w"]) / 2.0,
        wheel_spin=spin_body,
        armature=p["J_w"] - spin_body,
        caster_front=p["c"] + side / 2.0,
        caster_rear=np.minimum(p["c"] - side / 2.0, -side / 4.0),
        caster_radius=p["r"] / 2.0,
        rear_gap=p["r"] / 20.0,
    )


def fleet_mjcf(
    params: RobotParams,
    friction: Any,
    timestep: float = 1e-3,
    integrator: Integrator = "implicitfast",
    solver: Mapping[str, str] = SOLVER_OPTIONS,
    contact: Mapping[str, str] | None = None,
) -> str:
    """One MJCF model of G robots (the leaves of `params` and `friction` of shape (G,) or
    scalars): robot k's bodies are `r{k}`, `r{k}_right`, `r{k}_left`, its motors `r{k}_right`
    and `r{k}_left`; qpos and qvel are robot by robot, NQ and NV numbers each.

    `solver`: attributes of <option> (default SOLVER_OPTIONS); `contact`: attributes added to
    every contact pair, over the default solref (contact_timeconst) and solimp (SOLIMP); both
    for experiments (benchmarks/bench_mujoco_step.py)."""
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    q = robot_geometry(params)
    mu = np.broadcast_to(np.atleast_1d(np.asarray(friction, np.float64)), q["r"].shape)
    bodies, pairs, motors = [], [], []
    pair = dict(
        solref=f"{_g(contact_timeconst(timestep))} 1", solimp=" ".join(_g(x) for x in SOLIMP)
    )
    pair_opts = " ".join(f'{k}="{v}"' for k, v in {**pair, **(contact or {})}.items())
    for k in range(q["r"].shape[0]):
        g = {name: float(v[k]) for name, v in q.items()}
        n = f"r{k}"
        wheels = []
        diametral, spin = _g(g["wheel_diametral"]), _g(g["wheel_spin"])
        wheel_inertia = f"{diametral} {spin} {diametral}"
        for side, y, damping in (("right", -g["R"], g["d1"]), ("left", g["R"], g["d2"])):
            wheels.append(f"""
      <body name="{n}_{side}" pos="0 {_g(y)} 0">
        <joint name="{n}_{side}" type="hinge" axis="0 1 0" damping="{_g(damping)}"
               armature="{_g(g["armature"])}"/>
        <inertial pos="0 0 0" mass="{_g(g["m_w"])}"
                  diaginertia="{wheel_inertia}"/>
        <geom name="{n}_{side}" type="sphere" size="{_g(g["r"])}" contype="0" conaffinity="0"
              group="3" rgba="0 0 0 0"/>
        <geom name="{n}_{side}_tyre" type="cylinder" size="{_g(g["r"])} {_g(g["r"] / 4)}"
              euler="90 0 0" contype="0" conaffinity="0" mass="0" rgba=".15 .15 .15 1"/>
      </body>""")
            pairs.append(
                f'    <pair geom1="floor" geom2="{n}_{side}" condim="3" '
                f'friction="{_g(mu[k])} {_g(mu[k])} 0 0 0" {pair_opts}/>'
            )
            motors.append(f'    <motor name="{n}_{side}" joint="{n}_{side}" gear="1"/>')
        for end in ("front", "rear"):
            pairs.append(f'    <pair geom1="floor" geom2="{n}_{end}" condim="1" {pair_opts}/>')
        casters = [
            f"""
      <geom name="{n}_{end}" type="sphere" size="{_g(g["caster_radius"])}"
            pos="{_g(g["caster_" + end])} 0 {_g(g["caster_radius"] - g["r"] + lift)}"
            contype="0" conaffinity="0" mass="0" rgba=".6 .6 .6 1"/>"""
            for end, lift in (("front", 0.0), ("rear", g["rear_gap"]))
        ]
        half = g["side"] / 2.0
        bodies.append(f"""
    <body name="{n}" pos="0 {_g(3.0 * k)} {_g(g["r"])}">
      <freejoint name="{n}"/>
      <inertial pos="{_g(g["c"])} 0 0" mass="{_g(g["m_b"])}"
                diaginertia="{_g(g["chassis_roll"])} {_g(g["chassis_pitch"])} {_g(g["J_c"])}"/>
      <geom name="{n}_chassis" type="box" pos="{_g(g["c"])} 0 {_g(g["height"] / 2)}"
            size="{_g(half)} {_g(min(half, 0.8 * g["R"]))} {_g(g["height"] / 2)}"
            contype="0" conaffinity="0" mass="0" rgba=".2 .4 .8 1"/>
{"".join(casters)}{"".join(wheels)}
    </body>""")
    opts = " ".join(f'{k}="{v}"' for k, v in solver.items())
    return f"""<mujoco model="phalanx-fleet">
  <compiler angle="degree" inertiafromgeom="false"/>
  <option timestep="{_g(timestep)}" integrator="{_MJCF_INTEGRATOR[integrator]}"
          gravity="0 0 {-GRAVITY}" {opts}/>
  <visual><global offwidth="1920" offheight="1080"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".85 .85 .85" rgb2=".7 .7 .7"
             width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
  </asset>
  <worldbody>
    <light pos="0 0 30" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 1" material="grid" contype="0" conaffinity="0"/>
{"".join(bodies)}
  </worldbody>
  <contact>
{chr(10).join(pairs)}
  </contact>
  <actuator>
{chr(10).join(motors)}
  </actuator>
</mujoco>
"""


# --- the plant ---------------------------------------------------------------------------------


class MujocoState(eqx.Module):
    """One robot's MuJoCo state (a group: a leading robot axis)."""

    qpos: Array  # (NQ,): axle centre (x, y, z), quaternion (w, x, y, z), right, left wheel angle
    qvel: Array  # (NV,): axle-centre velocity (world), angular velocity (body), wheel rates


def _yaw_quaternion(theta):
    return jnp.stack(
        [jnp.cos(theta / 2), jnp.zeros_like(theta), jnp.zeros_like(theta), jnp.sin(theta / 2)],
        -1,
    )


def _heading_and_up(quat):
    """The body x axis and the world z row of the rotation matrix of quaternion (w, x, y, z)."""
    w, x, y, z = (quat[..., i] for i in range(4))
    heading = jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], -1)
    z_row = jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)
    return heading, z_row


class MujocoUnicycle(Plant):
    """Wheel torques in, a MuJoCo rigid-body robot (module docstring), stepped on the host.

    The methods of the Plant seam are JAX functions of one robot's state (or of a group's,
    with a leading robot axis); `host_world` builds the group's MuJoCo model, which steps it."""

    input: ClassVar[Literal["torque", "velocity"]] = "torque"
    stepping: ClassVar[Literal["rates", "step", "host"]] = "host"
    params: RobotParams
    friction: Array  # Coulomb friction of the wheels on the floor
    timestep: float = eqx.field(static=True, default=1e-3)  # [s], MuJoCo's physics step
    integrator: str = eqx.field(static=True, default="implicitfast")  # one of INTEGRATORS

    def initial_state(self, pose: Vec3, velocity: Vec2) -> MujocoState:
        """Level, the wheels on the floor (sunk rest_penetration into it, so that they carry
        the robot's weight from the first physics step), rolling without slip."""
        p = self.params
        x, y, theta = pose[..., 0], pose[..., 1], pose[..., 2]
        v, omega = velocity[..., 0], velocity[..., 1]
        zero = jnp.zeros_like(x)
        z = jnp.broadcast_to(p.r - rest_penetration(self.timestep), x.shape)
        qpos = jnp.concatenate(
            [jnp.stack([x, y, z], -1), _yaw_quaternion(theta), jnp.stack([zero, zero], -1)], -1
        )
        qvel = jnp.stack(
            [
                v * jnp.cos(theta),
                v * jnp.sin(theta),
                zero,
                zero,
                zero,
                omega,
                (v + p.R * omega) / p.r,  # right wheel, at y = -R
                (v - p.R * omega) / p.r,  # left wheel
            ],
            -1,
        )
        return MujocoState(qpos=qpos, qvel=qvel)

    def pose(self, state: MujocoState) -> Vec3:
        """The axle centre (x, y) and the chassis's yaw from its quaternion."""
        w, qx, qy, qz = (state.qpos[..., 3 + i] for i in range(4))
        theta = jnp.arctan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        return jnp.stack([state.qpos[..., 0], state.qpos[..., 1], theta], -1)

    def velocity(self, state: MujocoState, command=None) -> Vec2:
        """The axle centre's velocity along the body x axis and the yaw rate (about world z)."""
        heading, z_row = _heading_and_up(state.qpos[..., 3:7])
        v = jnp.sum(heading * state.qvel[..., 0:3], -1)
        omega = jnp.sum(z_row * state.qvel[..., 3:6], -1)
        return jnp.stack([v, omega], -1)

    def wheel_angles(self, state: MujocoState) -> Vec2:
        """The hinges' angles (right, left): what the encoders count, slip included."""
        return state.qpos[..., 7:9]

    def rates(self, state, command, disturbance):
        raise NotImplementedError(
            "MujocoUnicycle is a host-stepped body (stepping = 'host'): MuJoCo integrates it, so "
            "it has no ODE right-hand side for diffrax; step it with host_world().step"
        )

    def host_world(self) -> MujocoWorld:
        """The fleet model of this group (leaves with a leading robot axis G, or scalars for
        one robot) and its MjData, built once."""
        xml = fleet_mjcf(self.params, self.friction, self.timestep, self.integrator)  # type: ignore[arg-type]
        return MujocoWorld(xml, self.timestep)


# --- the host side -----------------------------------------------------------------------------


class MujocoWorld:
    """A fleet model and its MjData, stepped on the host: numpy in and out.

    `step` is a function of its inputs: it writes the states into the MjData (kept between
    calls, so that nothing is allocated per call) and starts the solver cold."""

    def __init__(self, xml: str, timestep: float):
        mj = _mujoco()
        self.xml = xml
        self.timestep = float(timestep)
        self.model: mujoco.MjModel = mj.MjModel.from_xml_string(xml)
        self.data: mujoco.MjData = mj.MjData(self.model)
        self.n_robots = self.model.nu // 2
        assert self.model.nq == NQ * self.n_robots and self.model.nv == NV * self.n_robots
        self._mj_step = mj.mj_step
        self._renderers: dict[tuple[int, int], Any] = {}

    def substeps(self, dt: float) -> int:
        """Physics steps for an interval dt: ceil(dt / timestep) (a dt within 1e-9 of a
        multiple of the timestep is that multiple), 0 for dt = 0."""
        if dt <= 0.0:
            return 0
        return max(1, math.ceil(dt / self.timestep * (1.0 - 1e-9)))

    def _load(self, states: MujocoState) -> None:
        d = self.data
        d.qpos[:] = np.reshape(states.qpos, -1)
        d.qvel[:] = np.reshape(states.qvel, -1)
        d.qacc_warmstart[:] = 0.0  # a function of the inputs, not of the previous call
        d.time = 0.0

    def step(
        self, states: MujocoState, commands: np.ndarray, disturbances: np.ndarray, dt: float
    ) -> MujocoState:
        """The states after dt: `commands` (G, 2), (tau_right, tau_left) [N m], held over dt;
        `disturbances` (n, G, 2), row k the wheel disturbance tau_d of eq. (3) during physics
        substep k (n = substeps(dt), each dt / n long). dt = 0 returns `states`."""
        n = self.substeps(dt)
        if n == 0:
            return states
        m, d = self.model, self.data
        self._load(states)
        m.opt.timestep = dt / n
        tau = np.reshape(np.asarray(commands, np.float64), -1)
        dist = np.reshape(np.asarray(disturbances, np.float64), (n, tau.shape[0]))
        ctrl = d.ctrl
        if n == 1 or not (dist[1:] != dist[0]).any():  # held: MuJoCo loops over the substeps
            np.subtract(tau, dist[0], out=ctrl)  # eq. (3): tau_d opposes tau
            self._mj_step(m, d, n)
        else:
            for k in range(n):
                np.subtract(tau, dist[k], out=ctrl)
                self._mj_step(m, d)
        g = self.n_robots
        return MujocoState(qpos=d.qpos.reshape(g, NQ).copy(), qvel=d.qvel.reshape(g, NV).copy())

    def render(
        self, states: MujocoState, width: int = 640, height: int = 480, camera: Any = None
    ) -> np.ndarray:
        """An RGB image (height, width, 3) uint8 of the fleet in `states`, rendered offscreen.

        `camera`: None looks down at 60 degrees on the robots' centroid from far enough to see
        them all; or a mujoco.MjvCamera. Needs an OpenGL backend (MUJOCO_GL=egl or osmesa,
        see _mujoco); without one, a MujocoMissing error names the packages to install."""
        mj = _mujoco()
        key = (int(width), int(height))
        renderer = self._renderers.get(key)
        if renderer is None:
            try:
                renderer = mj.Renderer(self.model, height=key[1], width=key[0])
            except Exception as e:  # the backend's own errors: ImportError, OpenGL, FatalError
                raise MujocoMissing(
                    f"rendering needs an OpenGL backend (MUJOCO_GL="
                    f"{os.environ.get('MUJOCO_GL', '')!r} failed: {type(e).__name__}): "
                    "MUJOCO_GL=egl with Debian's libegl1 libegl-mesa0 libgl1-mesa-dri, or "
                    "MUJOCO_GL=osmesa with libosmesa6"
                ) from None
            self._renderers[key] = renderer
        self._load(states)
        mj.mj_forward(self.model, self.data)
        if camera is None:
            camera = mj.MjvCamera()
            xy = np.reshape(states.qpos, (self.n_robots, NQ))[:, :2]
            camera.lookat[:] = [*xy.mean(0), 0.0]
            spread = float(np.ptp(xy, axis=0).max()) if self.n_robots > 1 else 0.0
            camera.distance = max(6.0, 1.5 * spread)
            camera.elevation = -60.0
            camera.azimuth = 90.0
        renderer.update_scene(self.data, camera=camera)
        return renderer.render()

    def close(self) -> None:
        """Free the renderers' OpenGL contexts."""
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()
