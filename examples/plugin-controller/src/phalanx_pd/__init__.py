"""`my-pd`: a PD formation controller with computed torque, as a phalanx plug-in.

Outer loop (kinematic): the l-psi law of Desai, Ostrowski and Kumar (2001). The leader-follower
model, eq. (4) of the phalanx paper, is affine in the follower's velocity u = (v, omega):

    (l', psi') = f(leader) + G u,   G = [[-cos phi, d sin phi], [sin phi / l, d cos phi / l]]

so u_ref = G^-1 (-kp e - f + (l_d', psi_d')) makes e' = -kp e with the leader's received
velocity, the proportional part. It is saturated to |v| <= v_max, |omega| <= w_max (the
l/d factor of G^-1 asks for tens of rad/s at the start of paper-sine otherwise).

Inner loop: computed torque on the controller's own model of the robot, a rigid body of mass
`mass` and inertia `inertia` on two wheels of radius `r`, `R` from the centre (eq. (3) without
Coriolis and damping terms), with the velocity error as the derivative part:

    tau = M (kd (u_ref - u)),   M = [[m1, m2], [m1, -m2]],  m1 = r mass / 2,  m2 = r inertia / (2 R)

It has no state of its own and gives torques only, so it runs on the torque-level robot (the
default plant) and not on a velocity-driven one.
"""

from __future__ import annotations

import jax.numpy as jnp
import pydantic
from jax import Array

import phalanx as px


class PDOptions(pydantic.BaseModel):
    """The scenario keys of `my-pd` (SI units); defaults: the paper's robot."""

    kp: float = pydantic.Field(3.0, gt=0, description="formation error rate [1/s]")
    kd: float = pydantic.Field(20.0, gt=0, description="velocity loop rate [1/s]")
    v_max: float = pydantic.Field(2.0, gt=0, description="saturation of v_ref [m/s]")
    w_max: float = pydantic.Field(4.0, gt=0, description="saturation of omega_ref [rad/s]")
    mass: float = pydantic.Field(32.0, gt=0, description="body and wheels [kg]")
    inertia: float = pydantic.Field(19.45, gt=0, description="about the axle centre [kg m^2]")
    r: float = pydantic.Field(0.15, gt=0, description="wheel radius [m]")
    R: float = pydantic.Field(0.75, gt=0, description="half the track width [m]")


def _wrap(angle: Array) -> Array:
    return jnp.pi - jnp.mod(jnp.pi - angle, 2.0 * jnp.pi)


class PDController(px.FollowerController):
    """PD on the l-psi errors with computed torque (the fields are PDOptions' keys)."""

    kp: Array
    kd: Array
    v_max: Array
    w_max: Array
    mass: Array
    inertia: Array
    r: Array
    R: Array

    def initial_state(self, m: px.Measurement, received: Array):
        return ()  # no state of its own

    def __call__(self, state, m: px.Measurement, received: Array):
        theta_i, v_i, w_i = received[0], received[1], received[2]
        psi = m.phi + theta_i - m.theta
        e1, e2 = m.l - m.l_d, _wrap(psi - m.psi_d)
        # eq. (4): (l', psi') = f + G u; ask for e' = -kp e
        f = jnp.stack([v_i * jnp.cos(psi), w_i - v_i * jnp.sin(psi) / m.l])
        target = jnp.stack([m.l_d_dot - self.kp * e1, m.psi_d_dot - self.kp * e2]) - f
        s, c = jnp.sin(m.phi), jnp.cos(m.phi)
        G = jnp.array([[-c, m.d * s], [s / m.l, m.d * c / m.l]])
        u_ref = jnp.linalg.solve(G, target)
        u_ref = jnp.clip(u_ref, -jnp.stack([self.v_max, self.w_max]),
                         jnp.stack([self.v_max, self.w_max]))  # fmt: skip
        accel = self.kd * (u_ref - m.velocity)
        m1, m2 = self.r * self.mass / 2.0, self.r * self.inertia / (2.0 * self.R)
        tau = jnp.stack([m1 * accel[0] + m2 * accel[1], m1 * accel[0] - m2 * accel[1]])
        nan2 = jnp.full(2, jnp.nan)
        signals = px.ControllerSignals.of(e1=e1, e2=e2, alpha=u_ref, e4=m.velocity - u_ref,
                                          alpha_f=nan2)  # fmt: skip
        return tau, (), signals


def register() -> None:
    """The entry point: phalanx calls it the first time a scenario names `my-pd`."""
    px.register_controller("my-pd", PDController, PDOptions)
