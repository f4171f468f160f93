"""phalanx's torque-level dynamics (eq. 3) against an independent constrained Lagrangian.

Nothing here re-types the paper's M, C, D, m1, m2 or J. The reference is built from geometry:

* generalised coordinates q = (x, y, theta, phi_R, phi_L): axle-centre position, heading, wheel
  spin angles;
* three rigid bodies placed in 3-D by a position and a rotation matrix as functions of q: the
  chassis (centre of mass a distance c ahead of the axle centre along the heading), the right
  wheel (at -R along the left-pointing normal) and the left wheel (at +R);
* body velocities and angular velocities by complex-step differentiation of those placements
  (exact to round-off, no truncation error), kinetic energy T(q, qdot) summed over the bodies,
  generalised mass matrix M(q) by polarisation of the quadratic form T, Coriolis/centripetal
  vector c(q, qdot) = Mdot qdot - dT/dq with dM/dq by central finite differences;
* contact constraints (the material point of each wheel touching the ground has zero velocity),
  wheel torques, viscous wheel friction and the disturbance as generalised forces on phi_R, phi_L;
* reduced (Lagrange-d'Alembert) equations S^T (M qddot + c - Q) = 0 with qdot = S(q) (v, omega),
  solved for (v', omega') and compared with `phalanx.robots.velocity_derivative`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phalanx.robots._dynamics import (
    PAPER_ROBOT,
    RobotParams,
    coriolis_matrix,
    damping_matrix,
    input_matrix_B,
    mass_matrix,
    paper_robot_params,
    velocity_derivative,
)

jax.config.update("jax_enable_x64", True)

N_Q = 5  # q = (x, y, theta, phi_R, phi_L)
H_CS = 1e-30  # complex-step size: derivative = Im f(q + i h dq) / h, exact to round-off
H_FD = 1e-6  # central finite-difference step for dM/dq, dA/dq (as in the brief)
CHASSIS_COM_HEIGHT = 0.4  # irrelevant for planar motion; only there to make the geometry 3-D
CHASSIS_ROLL_PITCH_INERTIA = (7.0, 11.0)  # likewise irrelevant (the chassis only yaws)

# Tolerance. The reference's mass matrix is exact to round-off (complex step + polarisation).
# dM/dq comes from central differences with h = 1e-6: truncation ~ h^2 |M'''| ~ 1e-12 |M| and
# round-off ~ eps |M| / h ~ 1e-10 |M|, so the velocity-dependent forces carry a relative error of
# ~1e-10. RTOL = 1e-6 leaves four orders of magnitude of head-room while still being ~1e5 times
# smaller than any modelling error of interest (a wrong factor, a missing omega, a sign). Since
# (v', omega') can be small by cancellation of large terms, each component is compared with
# rtol * (|value| + the magnitude of the terms that were summed to get it).
RTOL = 1e-6


# ----------------------------------------------------------------------------- parameters


def random_params(rng: np.random.Generator) -> dict[str, float]:
    """A physically plausible robot, spread well around the paper's one."""
    return dict(
        R=rng.uniform(0.1, 1.0),
        r=rng.uniform(0.03, 0.4),
        c=rng.uniform(-0.5, 0.8),  # centre of mass ahead of (c > 0) or behind the axle
        m_b=rng.uniform(2.0, 80.0),
        m_w=rng.uniform(0.1, 5.0),
        J_c=rng.uniform(0.05, 25.0),
        J_w=rng.uniform(1e-4, 0.1),
        J_m=rng.uniform(1e-4, 0.1),
        d1=rng.uniform(0.0, 10.0),
        d2=rng.uniform(0.0, 10.0),
    )


def to_phalanx(prm: dict[str, float]) -> RobotParams:
    return RobotParams(**{k: jnp.asarray(v, dtype=jnp.float64) for k, v in prm.items()})


def to_phalanx_batch(prms: list[dict[str, float]]) -> RobotParams:
    """Leaves with a leading robot axis."""
    return RobotParams(**{k: jnp.asarray([p[k] for p in prms], dtype=jnp.float64) for k in prms[0]})


# ----------------------------------------------------------------------------- geometry


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    z, o = 0.0 * a, 1.0 + 0.0 * a
    return np.array([[c, -s, z], [s, c, z], [z, z, o]])


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    z, o = 0.0 * a, 1.0 + 0.0 * a
    return np.array([[c, z, s], [z, o, z], [-s, z, c]])


def bodies(prm: dict[str, float], q: np.ndarray):
    """[(mass, body-frame inertia tensor, position of the COM, rotation matrix)] as functions of q.

    Works for complex q (complex-step differentiation). The body frame of the chassis has x along
    the heading, y to the left, z up. A wheel spins about its body y axis (the axle); a positive
    phi rotation about +y rolls the wheel forwards (+x of the chassis).
    """
    x, y, th, ph_r, ph_l = q
    base = np.array([x, y, 0.0 * x])
    rz = rot_z(th)
    jxx, jyy = CHASSIS_ROLL_PITCH_INERTIA
    chassis = (
        prm["m_b"],
        np.diag([jxx, jyy, prm["J_c"]]),
        base + rz @ np.array([prm["c"], 0.0, CHASSIS_COM_HEIGHT]),
        rz,
    )
    # The paper's J = m_b c^2 + 2 m_w R^2 + J_c + J_m counts the wheels' diametral (yaw) inertia
    # J_m once for the pair, so each wheel gets a diametral inertia of J_m / 2 (about any axis
    # through its centre perpendicular to the axle: the wheel is axisymmetric).
    wheel_inertia = np.diag([prm["J_m"] / 2.0, prm["J_w"], prm["J_m"] / 2.0])
    right = (
        prm["m_w"],
        wheel_inertia,
        base + rz @ np.array([0.0, -prm["R"], prm["r"]]),
        rz @ rot_y(ph_r),
    )
    left = (
        prm["m_w"],
        wheel_inertia,
        base + rz @ np.array([0.0, prm["R"], prm["r"]]),
        rz @ rot_y(ph_l),
    )
    return [chassis, right, left]


def body_rates(prm: dict[str, float], q: np.ndarray, qdot: np.ndarray):
    """[(mass, inertia, COM velocity, body-frame angular velocity, world angular velocity)]."""
    real = bodies(prm, q)
    pert = bodies(prm, q + 1j * H_CS * qdot)
    out = []
    for (m, inertia, _, rot), (_, _, pos_c, rot_c) in zip(real, pert, strict=True):
        vel = np.imag(pos_c) / H_CS
        rot_dot = np.imag(rot_c) / H_CS
        w_body = rot.T @ rot_dot  # skew-symmetric
        w_world = rot_dot @ rot.T
        out.append(
            (
                m,
                inertia,
                vel,
                np.array([w_body[2, 1], w_body[0, 2], w_body[1, 0]]),
                np.array([w_world[2, 1], w_world[0, 2], w_world[1, 0]]),
            )
        )
    return out


def kinetic_energy(prm: dict[str, float], q: np.ndarray, qdot: np.ndarray) -> float:
    """T = sum over bodies of m |v_com|^2 / 2 + w_b^T I w_b / 2."""
    return sum(
        0.5 * m * vel @ vel + 0.5 * w_b @ inertia @ w_b
        for m, inertia, vel, w_b, _ in body_rates(prm, q, qdot)
    )


def gen_mass_matrix(prm: dict[str, float], q: np.ndarray) -> np.ndarray:
    """M(q) = d^2 T / dqdot^2, by polarisation of the quadratic form T(q, .)."""
    eye = np.eye(N_Q)
    t_ii = np.array([kinetic_energy(prm, q, eye[i]) for i in range(N_Q)])
    m = np.diag(2.0 * t_ii)
    for i in range(N_Q):
        for j in range(i + 1, N_Q):
            m[i, j] = m[j, i] = kinetic_energy(prm, q, eye[i] + eye[j]) - t_ii[i] - t_ii[j]
    return m


def mass_matrix_gradient(prm: dict[str, float], q: np.ndarray) -> np.ndarray:
    """dM/dq_k (k, i, j) by central differences."""
    eye = np.eye(N_Q)
    return np.array(
        [
            (gen_mass_matrix(prm, q + H_FD * eye[k]) - gen_mass_matrix(prm, q - H_FD * eye[k]))
            / (2.0 * H_FD)
            for k in range(N_Q)
        ]
    )


def coriolis_vector(prm: dict[str, float], q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
    """c(q, qdot) = Mdot qdot - dT/dq.

    Mdot = sum_k dM/dq_k qdot_k and dT/dq_k = qdot^T dM/dq_k qdot / 2.
    """
    dm = mass_matrix_gradient(prm, q)
    m_dot = np.einsum("kij,k->ij", dm, qdot)
    dt_dq = 0.5 * np.einsum("kij,i,j->k", dm, qdot, qdot)
    return m_dot @ qdot - dt_dq


def contact_velocity_matrix(prm: dict[str, float], q: np.ndarray) -> np.ndarray:
    """(4, 5): horizontal velocity of each wheel's material contact point, linear in qdot."""
    rows = np.zeros((4, N_Q))
    down = np.array([0.0, 0.0, -prm["r"]])
    eye = np.eye(N_Q)
    for k in range(N_Q):
        rates = body_rates(prm, q, eye[k])
        for w, (_, _, vel, _, w_world) in enumerate(rates[1:]):
            rows[2 * w : 2 * w + 2, k] = (vel + np.cross(w_world, down))[:2]
    return rows


def constraint_matrix(prm: dict[str, float], q: np.ndarray) -> np.ndarray:
    """A(q) (3, 5): an orthonormal basis of the rows of the contact constraints (rank 3)."""
    a4 = contact_velocity_matrix(prm, q)
    _, sv, vt = np.linalg.svd(a4)
    assert sv[2] > 1e-8 * sv[0] and sv[3] < 1e-12 * sv[0], sv  # exactly three independent
    return vt[:3]


def admissible_basis(prm: dict[str, float], q: np.ndarray) -> np.ndarray:
    """S(q) (5, 2): qdot = S (v, omega) with phi_R' = (v + R omega)/r, phi_L' = (v - R omega)/r."""
    th = q[2]
    R, r = prm["R"], prm["r"]
    return np.array(
        [
            [np.cos(th), 0.0 * th],
            [np.sin(th), 0.0 * th],
            [0.0 * th, 1.0 + 0.0 * th],
            [1.0 / r + 0.0 * th, R / r + 0.0 * th],
            [1.0 / r + 0.0 * th, -R / r + 0.0 * th],
        ]
    )


def generalised_forces(prm, qdot, tau, tau_d) -> np.ndarray:
    """Q: wheel torque minus disturbance minus viscous friction, on phi_R and phi_L only."""
    q_f = np.zeros(N_Q)
    q_f[3] = tau[0] - tau_d[0] - prm["d1"] * qdot[3]
    q_f[4] = tau[1] - tau_d[1] - prm["d2"] * qdot[4]
    return q_f


def lagrangian_acceleration(prm, q, vel, tau, tau_d):
    """(v', omega') from S^T (M (S nu' + Sdot nu) + c - Q) = 0, and a per-component term scale."""
    s = admissible_basis(prm, q)
    qdot = s @ vel
    s_dot = np.imag(admissible_basis(prm, q + 1j * H_CS * qdot)) / H_CS
    m = gen_mass_matrix(prm, q)
    c = coriolis_vector(prm, q, qdot)
    q_f = generalised_forces(prm, qdot, tau, tau_d)
    m_red = s.T @ m @ s
    velocity_terms = s.T @ (m @ s_dot @ vel + c)
    forces = s.T @ q_f
    acc = np.linalg.solve(m_red, forces - velocity_terms)
    # Magnitude of everything that was summed, mapped through the (diagonally dominant) inverse.
    scale = np.abs(np.linalg.inv(m_red)) @ (
        np.abs(velocity_terms) + np.abs(s.T) @ np.abs(q_f) + np.abs(m_red) @ np.abs(acc)
    )
    return acc, scale


def kkt_acceleration(prm, q, vel, tau, tau_d):
    """Second route, with Lagrange multipliers instead of the S-projection.

    [M A^T; A 0] [qddot; lambda] = [Q - c; -Adot qdot].

    Uses the rank-deficient (4, 5) contact matrix (smooth in q), solved by least squares: qddot
    is unique even though lambda is not. Then v' = heading . (x'', y''), omega' = theta''.
    """
    qdot = admissible_basis(prm, q) @ vel
    m = gen_mass_matrix(prm, q)
    c = coriolis_vector(prm, q, qdot)
    q_f = generalised_forces(prm, qdot, tau, tau_d)
    a = contact_velocity_matrix(prm, q)
    a_dot = (
        contact_velocity_matrix(prm, q + H_FD * qdot)
        - contact_velocity_matrix(prm, q - H_FD * qdot)
    ) / (2.0 * H_FD)
    kkt = np.block([[m, a.T], [a, np.zeros((4, 4))]])
    rhs = np.concatenate([q_f - c, -a_dot @ qdot])
    sol = np.linalg.lstsq(kkt, rhs, rcond=1e-12)[0]
    qdd = sol[:N_Q]
    th = q[2]
    return np.array([np.cos(th) * qdd[0] + np.sin(th) * qdd[1], qdd[2]])


def random_state(rng: np.random.Generator):
    q = np.array(
        [
            rng.uniform(-100.0, 100.0),
            rng.uniform(-100.0, 100.0),
            rng.uniform(-4 * np.pi, 4 * np.pi),
            rng.uniform(-50.0, 50.0),
            rng.uniform(-50.0, 50.0),
        ]
    )
    vel = rng.uniform(-3.0, 3.0, size=2)
    tau = rng.uniform(-30.0, 30.0, size=2)
    tau_d = rng.uniform(-5.0, 5.0, size=2)
    return q, vel, tau, tau_d


def phalanx_acceleration(prm, vel, tau, tau_d) -> np.ndarray:
    return np.asarray(
        velocity_derivative(to_phalanx(prm), jnp.asarray(vel), jnp.asarray(tau), jnp.asarray(tau_d))
    )


def assert_close(actual, expected, scale, rtol=RTOL):
    err = np.abs(np.asarray(actual) - np.asarray(expected))
    bound = rtol * (np.abs(expected) + scale)
    assert np.all(err <= bound), f"actual={actual} expected={expected} err={err} bound={bound}"


# ----------------------------------------------------------------------------- reference sanity


def test_jax_runs_in_float64():
    assert jnp.zeros(()).dtype == jnp.float64


def test_reference_constraints_match_the_parametrisation():
    """A(q) has rank 3 and the admissible velocities S(q) (v, omega) are exactly its null space."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        prm = random_params(rng)
        q = random_state(rng)[0]
        a = constraint_matrix(prm, q)
        s = admissible_basis(prm, q)
        np.testing.assert_allclose(a @ s, 0.0, atol=1e-12)
        assert np.linalg.matrix_rank(np.hstack([a.T, s]), tol=1e-10) == N_Q


def test_reference_mass_matrix_is_a_pure_geometry_result():
    """Sanity of the reference itself: M(q) symmetric positive definite, energy of pure drive."""
    rng = np.random.default_rng(2)
    prm = random_params(rng)
    q = random_state(rng)[0]
    m = gen_mass_matrix(prm, q)
    np.testing.assert_allclose(m, m.T, atol=1e-14)
    assert np.all(np.linalg.eigvalsh(m) > 0)
    # Straight translation with wheels locked: only the translating masses count.
    qdot = np.array([np.cos(q[2]), np.sin(q[2]), 0.0, 0.0, 0.0])
    np.testing.assert_allclose(
        kinetic_energy(prm, q, qdot), 0.5 * (prm["m_b"] + 2 * prm["m_w"]), rtol=1e-14
    )


# ----------------------------------------------------------------------------- main comparison


@pytest.mark.slow
def test_velocity_derivative_matches_lagrangian_200_draws():
    """200 random robots, poses, velocities, torques and disturbances (batched phalanx call)."""
    rng = np.random.default_rng(20240613)
    prms, states = [], []
    for _ in range(200):
        prms.append(random_params(rng))
        states.append(random_state(rng))
    vel = np.array([s[1] for s in states])
    tau = np.array([s[2] for s in states])
    tau_d = np.array([s[3] for s in states])
    got = np.asarray(
        velocity_derivative(
            to_phalanx_batch(prms), jnp.asarray(vel), jnp.asarray(tau), jnp.asarray(tau_d)
        )
    )
    assert got.shape == (200, 2)
    worst = 0.0
    for i, (prm, (q, v, t, td)) in enumerate(zip(prms, states, strict=True)):
        ref, scale = lagrangian_acceleration(prm, q, v, t, td)
        assert_close(got[i], ref, scale)
        worst = max(worst, float(np.max(np.abs(got[i] - ref) / (np.abs(ref) + scale))))
    assert worst < RTOL


def test_kkt_route_agrees_with_projection_and_phalanx():
    """Lagrange multipliers instead of the S-projection, on a handful of draws."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        prm = random_params(rng)
        q, vel, tau, tau_d = random_state(rng)
        ref, scale = lagrangian_acceleration(prm, q, vel, tau, tau_d)
        assert_close(kkt_acceleration(prm, q, vel, tau, tau_d), ref, scale)
        assert_close(phalanx_acceleration(prm, vel, tau, tau_d), ref, scale)


def test_paper_robot_matches_lagrangian():
    prm = dict(PAPER_ROBOT)
    rng = np.random.default_rng(3)
    p = paper_robot_params()
    for _ in range(20):
        q, vel, tau, tau_d = random_state(rng)
        ref, scale = lagrangian_acceleration(prm, q, vel, tau, tau_d)
        got = np.asarray(
            velocity_derivative(p, jnp.asarray(vel), jnp.asarray(tau), jnp.asarray(tau_d))
        )
        assert_close(got, ref, scale)


finite = dict(allow_nan=False, allow_infinity=False)


@st.composite
def draws(draw):
    prm = dict(
        R=draw(st.floats(0.1, 1.0, **finite)),
        r=draw(st.floats(0.03, 0.4, **finite)),
        c=draw(st.floats(-0.5, 0.8, **finite)),
        m_b=draw(st.floats(2.0, 80.0, **finite)),
        m_w=draw(st.floats(0.1, 5.0, **finite)),
        J_c=draw(st.floats(0.05, 25.0, **finite)),
        J_w=draw(st.floats(1e-4, 0.1, **finite)),
        J_m=draw(st.floats(1e-4, 0.1, **finite)),
        d1=draw(st.floats(0.0, 10.0, **finite)),
        d2=draw(st.floats(0.0, 10.0, **finite)),
    )
    q = np.array(
        [
            draw(st.floats(-100.0, 100.0, **finite)),
            draw(st.floats(-100.0, 100.0, **finite)),
            draw(st.floats(-10.0, 10.0, **finite)),
            draw(st.floats(-50.0, 50.0, **finite)),
            draw(st.floats(-50.0, 50.0, **finite)),
        ]
    )
    vel = np.array([draw(st.floats(-5.0, 5.0, **finite)) for _ in range(2)])
    tau = np.array([draw(st.floats(-50.0, 50.0, **finite)) for _ in range(2)])
    tau_d = np.array([draw(st.floats(-10.0, 10.0, **finite)) for _ in range(2)])
    return prm, q, vel, tau, tau_d


@settings(max_examples=100, deadline=None)
@given(draws())
def test_velocity_derivative_matches_lagrangian_hypothesis(sample):
    prm, q, vel, tau, tau_d = sample
    ref, scale = lagrangian_acceleration(prm, q, vel, tau, tau_d)
    assert_close(phalanx_acceleration(prm, vel, tau, tau_d), ref, scale)


# ----------------------------------------------------------------------------- structure


def test_b_times_m_is_diag_m1_m2_exactly():
    rng = np.random.default_rng(4)
    for prm in [dict(PAPER_ROBOT)] + [random_params(rng) for _ in range(20)]:
        p = to_phalanx(prm)
        bm = np.asarray(input_matrix_B() @ mass_matrix(p))
        np.testing.assert_array_equal(bm, np.diag([float(p.m1), float(p.m2)]))


def test_mass_matrix_is_the_reduced_lagrangian_inertia_in_wheel_rows():
    """S^T M(q) S = W^T M_phalanx, W = d(phi_R', phi_L')/d(v, omega): eq. 3's wheel-row split."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        prm = random_params(rng)
        q = random_state(rng)[0]
        s = admissible_basis(prm, q)
        w = s[3:5]
        m_red = s.T @ gen_mass_matrix(prm, q) @ s
        np.testing.assert_allclose(
            w.T @ np.asarray(mass_matrix(to_phalanx(prm))), m_red, rtol=1e-12, atol=1e-12
        )


def printed_paper_acceleration(prm, vel, tau, tau_d) -> np.ndarray:
    """Eq. 3 with C exactly as printed, C = r m_b c/(2R) [[1, -R], [-1, -R]] (no omega)."""
    p = to_phalanx(prm)
    c_printed = (
        prm["r"]
        * prm["m_b"]
        * prm["c"]
        / (2 * prm["R"])
        * np.array([[1.0, -prm["R"]], [-1.0, -prm["R"]]])
    )
    m = np.asarray(mass_matrix(p))
    d = np.asarray(damping_matrix(p))
    return np.linalg.solve(m, tau - c_printed @ vel - d @ vel - tau_d)


def test_printed_coriolis_matrix_does_not_match_lagrangian():
    """The typo would be caught: with omega != 1 rad/s the printed C gives wrong accelerations."""
    prm = dict(PAPER_ROBOT)
    q = np.array([1.0, -2.0, 0.3, 0.0, 0.0])
    tau, tau_d = np.array([3.0, -1.0]), np.zeros(2)
    for vel in ([1.0, 0.5], [-0.8, 2.0], [1.5, -0.3], [2.0, 0.0]):
        vel = np.array(vel)
        ref, scale = lagrangian_acceleration(prm, q, vel, tau, tau_d)
        printed = printed_paper_acceleration(prm, vel, tau, tau_d)
        rel = np.max(np.abs(printed - ref) / (np.abs(ref) + scale))
        assert rel > 1e3 * RTOL, (vel, printed, ref)
        assert_close(phalanx_acceleration(prm, vel, tau, tau_d), ref, scale)
    # ... and over random robots coasting without friction, where only the velocity terms act
    # (omega kept away from 1 rad/s, where printed and corrected C coincide; c away from 0).
    rng = np.random.default_rng(6)
    for _ in range(30):
        prm = random_params(rng) | dict(d1=0.0, d2=0.0)
        prm["c"] = rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 0.8)
        q, vel, _, _ = random_state(rng)
        vel[0] = rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 3.0)
        vel[1] = rng.choice([-1.0, 1.0]) * (rng.uniform(0.2, 0.8) + rng.choice([0.0, 1.5]))
        zero = np.zeros(2)
        ref, scale = lagrangian_acceleration(prm, q, vel, zero, zero)
        printed = printed_paper_acceleration(prm, vel, zero, zero)
        assert np.max(np.abs(printed - ref) / (np.abs(ref) + scale)) > 0.05, (prm, vel)
        assert_close(phalanx_acceleration(prm, vel, zero, zero), ref, scale)


def test_coriolis_vanishes_without_rotation():
    rng = np.random.default_rng(8)
    for _ in range(20):
        prm = random_params(rng)
        q = random_state(rng)[0]
        vel = np.array([rng.uniform(-5.0, 5.0), 0.0])
        cv = np.asarray(coriolis_matrix(to_phalanx(prm), jnp.asarray(vel))) @ vel
        np.testing.assert_array_equal(cv, 0.0)
        # The reference agrees: the velocity-dependent reduced forces vanish at omega = 0.
        s = admissible_basis(prm, q)
        qdot = s @ vel
        s_dot = np.imag(admissible_basis(prm, q + 1j * H_CS * qdot)) / H_CS
        m = gen_mass_matrix(prm, q)
        velocity_terms = s.T @ (m @ s_dot @ vel + coriolis_vector(prm, q, qdot))
        np.testing.assert_allclose(velocity_terms, 0.0, atol=1e-7 * np.abs(m).max() * vel @ vel)


def test_reference_is_invariant_to_pose():
    """Position, heading and wheel angles do not enter the reduced dynamics (phalanx: no pose)."""
    rng = np.random.default_rng(9)
    prm = random_params(rng)
    _, vel, tau, tau_d = random_state(rng)
    got = phalanx_acceleration(prm, vel, tau, tau_d)
    accs = []
    for _ in range(15):
        q = random_state(rng)[0]
        ref, scale = lagrangian_acceleration(prm, q, vel, tau, tau_d)
        assert_close(got, ref, scale)
        accs.append(ref)
    accs = np.array(accs)
    np.testing.assert_allclose(
        accs, np.broadcast_to(accs[0], accs.shape), rtol=RTOL, atol=RTOL * np.abs(accs[0]).max()
    )


# ----------------------------------------------------------------------------- energy


def energy_rate(prm, q, vel, acc, h=H_FD) -> float:
    """dT/dt along the motion with (v', omega') = acc, by central differences of the reference T.

    The path q(s) = q + s qdot + s^2/2 qddot, qdot(s) = qdot + s qddot has the true first
    derivative at s = 0, so the central difference converges (O(h^2)) to dT/dt. T itself is
    exact to round-off (complex step), so h = 1e-6 gives ~1e-10 relative error; with h = 1e-4
    the O(h^2) truncation (fast wheels, large wheel accelerations) already reaches ~2e-6.
    """
    s = admissible_basis(prm, q)
    qdot = s @ vel
    s_dot = np.imag(admissible_basis(prm, q + 1j * H_CS * qdot)) / H_CS
    qdd = s @ acc + s_dot @ vel

    def t_at(step):
        return kinetic_energy(prm, q + step * qdot + 0.5 * step**2 * qdd, qdot + step * qdd)

    return (t_at(h) - t_at(-h)) / (2.0 * h)


def test_unforced_energy_decays_by_wheel_friction():
    """tau = tau_d = 0: dT/dt = -(d1 phi_R'^2 + d2 phi_L'^2) <= 0 with phalanx's accelerations."""
    rng = np.random.default_rng(10)
    for _ in range(30):
        prm = random_params(rng)
        q, vel, _, _ = random_state(rng)
        acc = phalanx_acceleration(prm, vel, np.zeros(2), np.zeros(2))
        wheel = admissible_basis(prm, q)[3:5] @ vel
        dissipation = prm["d1"] * wheel[0] ** 2 + prm["d2"] * wheel[1] ** 2
        rate = energy_rate(prm, q, vel, acc)
        scale = dissipation + kinetic_energy(prm, q, admissible_basis(prm, q) @ vel)
        assert rate <= 1e-7 * scale
        assert rate == pytest.approx(-dissipation, abs=1e-6 * scale)


def test_power_balance_with_torques():
    """dT/dt = (tau - tau_d) . (phi_R', phi_L') - d1 phi_R'^2 - d2 phi_L'^2, and D dissipates."""
    rng = np.random.default_rng(11)
    for _ in range(30):
        prm = random_params(rng)
        q, vel, tau, tau_d = random_state(rng)
        acc = phalanx_acceleration(prm, vel, tau, tau_d)
        wheel = admissible_basis(prm, q)[3:5] @ vel
        dissipation = prm["d1"] * wheel[0] ** 2 + prm["d2"] * wheel[1] ** 2
        power_in = (tau - tau_d) @ wheel
        scale = dissipation + abs(power_in) + kinetic_energy(prm, q, admissible_basis(prm, q) @ vel)
        assert energy_rate(prm, q, vel, acc) == pytest.approx(
            power_in - dissipation, abs=1e-6 * scale
        )
        # phalanx's D, in wheel rows, is exactly the friction power: wheel . (D v) = dissipation.
        d = np.asarray(damping_matrix(to_phalanx(prm)))
        assert wheel @ (d @ vel) == pytest.approx(dissipation, rel=1e-12, abs=1e-14)
        assert wheel @ (d @ vel) >= 0.0
