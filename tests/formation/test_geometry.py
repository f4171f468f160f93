"""Eq. (1) `pair_geometry`, eq. (4) `lpsi_rates` and `wrap_angle`.

* eq. (4) is the time derivative of eq. (1) along the unicycle kinematics (2): checked against
  forward-mode AD (jax.jvp) and, independently, a central finite difference;
* hand-computed l, phi, psi for the leader ahead of / behind / left / right of the sensor;
* wrap_angle maps to (-pi, pi];
* l, phi, psi are invariant under a rigid motion of the plane applied to both robots.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from phalanx.formation._geometry import lpsi_rates, pair_geometry, wrap_angle
from phalanx.robots._kinematics import unicycle_rates

PI = math.pi

# ------------------------------------------------------------------------ compiled once per module

geometry = jax.jit(pair_geometry)
wrap = jax.jit(wrap_angle)


@jax.jit
def geometry_and_rates(leader, follower, vel_leader, vel_follower, d):
    """(eq. 1, its jvp along eq. 2, eq. 4) at one state."""
    tangents = (unicycle_rates(leader, vel_leader), unicycle_rates(follower, vel_follower))
    geom, dgeom = jax.jvp(lambda a, b: pair_geometry(a, b, d), (leader, follower), tangents)
    model = lpsi_rates(geom, vel_leader, vel_follower, d)
    return geom, dgeom, model


# ------------------------------------------------------------------------------------- strategies

coord = st.floats(-10.0, 10.0)
heading = st.floats(-2.0 * PI, 2.0 * PI)  # deliberately not wrapped
speed = st.floats(-2.0, 2.0)
turn = st.floats(-2.0, 2.0)
poses = st.tuples(coord, coord, heading).map(np.array)
velocities = st.tuples(speed, turn).map(np.array)
offsets = st.floats(0.05, 1.5)


def hand_rates(pose: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """Eq. (2) re-typed in numpy (independent of phalanx.robots.unicycle_rates)."""
    v, w = velocity
    return np.array([v * math.cos(pose[2]), v * math.sin(pose[2]), w])


def sensor_distance(leader: np.ndarray, follower: np.ndarray, d: float) -> float:
    sx = follower[0] + d * math.cos(follower[2])
    sy = follower[1] + d * math.sin(follower[2])
    return math.hypot(leader[0] - sx, leader[1] - sy)


def angle_diff(a, b) -> float:
    """a - b reduced to [-pi, pi] (independent of phalanx.wrap_angle)."""
    return math.remainder(float(a) - float(b), 2.0 * PI)


# ------------------------------------------------------------------------- eq. (4) = d/dt eq. (1)


@settings(max_examples=150, deadline=None)
@given(poses, poses, velocities, velocities, offsets)
def test_lpsi_rates_is_time_derivative_of_pair_geometry(leader, follower, vl, vf, d):
    # l is bounded away from 0: there eq. (4) divides by l and bearing is ill-conditioned.
    assume(sensor_distance(leader, follower, d) > 0.5)
    geom, dgeom, (l_dot, psi_dot) = geometry_and_rates(leader, follower, vl, vf, d)

    # (a) forward-mode AD of eq. (1) along eq. (2). Both sides are exact formulas evaluated in
    # float64; with |terms| <= ~20 they agree to ~1e-14, so 1e-9 only absorbs round-off.
    np.testing.assert_allclose(float(dgeom.l), float(l_dot), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(float(dgeom.psi), float(psi_dot), rtol=1e-9, atol=1e-9)
    # phi' = th_j' - bearing' and psi' = phi' + w_i - w_j (psi = phi + th_i - th_j)
    np.testing.assert_allclose(
        float(dgeom.psi), float(dgeom.phi) + vl[1] - vf[1], rtol=1e-9, atol=1e-9
    )

    # (b) central finite difference along the same velocities, with q' re-typed in numpy.
    # Truncation error h^2/6 |g'''|: the relative position moves at |r'| <= 2 + 2 + 1.5*2 = 7
    # and |r| > 0.5, so |bearing'''| <~ 6 (7/0.5)^3 ~ 2e4 -> ~3e-9 for h = 1e-6; round-off
    # ~ eps * |x| / (|r| h) ~ 2e-16 * 10 / (0.5 * 1e-6) ~ 4e-9. atol 1e-6 leaves a factor >100,
    # while any wrong sign or factor in eq. (4) is an O(0.1..10) error.
    h = 1e-6
    ql, qf = hand_rates(leader, vl), hand_rates(follower, vf)
    plus = geometry(leader + h * ql, follower + h * qf, d)
    minus = geometry(leader - h * ql, follower - h * qf, d)
    fd_l = (float(plus.l) - float(minus.l)) / (2 * h)
    fd_psi = angle_diff(plus.psi, minus.psi) / (2 * h)  # psi may wrap between the two
    np.testing.assert_allclose(fd_l, float(l_dot), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(fd_psi, float(psi_dot), rtol=1e-6, atol=1e-6)
    # and eq. (1)'s l itself against the numpy formula
    np.testing.assert_allclose(float(geom.l), sensor_distance(leader, follower, d), rtol=1e-13)


# ------------------------------------------------------------------------- hand-computed cases

# Follower at the origin heading +x with d = 1: the sensor is at (1, 0).
F0 = (0.0, 0.0, 0.0)
R2 = math.sqrt(2.0)
CASES = {
    # name: (leader pose, follower pose, d, l, phi, psi)
    "ahead": ((4.0, 0.0, 0.3), F0, 1.0, 3.0, 0.0, 0.3),
    "left": ((1.0, 2.0, 0.0), F0, 1.0, 2.0, -PI / 2, -PI / 2),
    "right": ((1.0, -2.0, 0.0), F0, 1.0, 2.0, PI / 2, PI / 2),
    # bearing pi: phi = 0 - pi = -pi, which wraps to +pi (the half-open interval's closed end)
    "behind": ((-2.0, 0.0, 0.0), F0, 1.0, 3.0, PI, PI),
    "behind, leader heading +y": ((-2.0, 0.0, PI / 2), F0, 1.0, 3.0, PI, -PI / 2),
    # atan of dy/dx (the paper's printed arctan) would give +-pi/4 here; atan2 gives +-3pi/4
    "behind-left": ((-2.0, 3.0, 0.0), F0, 1.0, 3.0 * R2, -3 * PI / 4, -3 * PI / 4),
    "behind-right": ((-2.0, -3.0, 0.0), F0, 1.0, 3.0 * R2, 3 * PI / 4, 3 * PI / 4),
    # follower heading +y, sensor at (0, 1): a leader at (-2, 1) is on its left
    "left of a follower heading +y": ((-2.0, 1.0, PI), (0.0, 0.0, PI / 2), 1.0, 2.0, -PI / 2, 0.0),
    # a follower heading 4 pi is the follower heading 0
    "unwrapped follower heading": ((4.0, 0.0, 0.3), (0.0, 0.0, 4 * PI), 1.0, 3.0, 0.0, 0.3),
    # bearing pi - 0.1, th_j = -3, th_i = -2.5: phi = -3 - pi + 0.1 -> pi - 2.9,
    # psi = -2.5 - pi + 0.1 -> pi - 2.4 (both wrap across -pi)
    "wrap across -pi": (
        (2.0 * math.cos(PI - 0.1), 2.0 * math.sin(PI - 0.1), -2.5),
        (0.0, 0.0, -3.0),
        0.0,
        2.0,
        PI - 2.9,
        PI - 2.4,
    ),
}


@pytest.mark.parametrize("case", CASES.values(), ids=list(CASES))
def test_pair_geometry_hand_computed(case):
    leader, follower, d, l, phi, psi = case
    g = geometry(jnp.array(leader), jnp.array(follower), d)
    assert float(g.l) == pytest.approx(l, abs=1e-12)
    # compared as numbers (not modulo 2 pi): the wrapped interval's end point matters
    assert float(g.phi) == pytest.approx(phi, abs=1e-12)
    assert float(g.psi) == pytest.approx(psi, abs=1e-12)


def test_pair_geometry_broadcasts_over_a_batch():
    names = list(CASES)
    batch = [CASES[n] for n in names if CASES[n][2] == 1.0]
    leaders = jnp.array([c[0] for c in batch])
    followers = jnp.array([c[1] for c in batch])
    g = geometry(leaders, followers, jnp.ones(len(batch)))
    np.testing.assert_allclose(np.asarray(g.l), [c[3] for c in batch], atol=1e-12)
    np.testing.assert_allclose(np.asarray(g.phi), [c[4] for c in batch], atol=1e-12)
    np.testing.assert_allclose(np.asarray(g.psi), [c[5] for c in batch], atol=1e-12)


# ------------------------------------------------------------------------------------ wrap_angle


@pytest.mark.parametrize(
    ("angle", "expected"),
    [
        (PI, PI),  # the closed end stays
        (-PI, PI),  # the open end maps to the closed one
        (3 * PI, PI),
        (-3 * PI, PI),
        (5 * PI, PI),
        (2 * PI, 0.0),
        (-2 * PI, 0.0),
        (0.0, 0.0),
        (1.5 * PI, -0.5 * PI),
        (-1.5 * PI, 0.5 * PI),
    ],
)
def test_wrap_angle_special_values(angle, expected):
    assert float(wrap(jnp.asarray(angle))) == pytest.approx(expected, abs=1e-14)


@settings(max_examples=200, deadline=None)
@given(st.floats(-100.0, 100.0))
def test_wrap_angle_range_and_congruence(angle):
    w = float(wrap(jnp.asarray(angle)))
    assert -PI < w <= PI
    turns = (angle - w) / (2 * PI)
    # mod of |angle| <= 100 loses at most ~ulp(100) ~ 1.4e-14
    assert abs(turns - round(turns)) < 1e-13


@settings(max_examples=200, deadline=None)
@given(st.floats(-PI + 1e-12, PI))
def test_wrap_angle_keeps_values_inside(angle):
    # pi - mod(pi - a, 2 pi) rounds twice at the scale of pi: |error| <= ulp(2 pi) = 8.9e-16.
    # (Within one ulp of -pi the rounded pi - a can reach 2 pi and the result becomes +pi: the
    # same angle, but not the same number; that sliver is excluded here and covered below.)
    assert float(wrap(jnp.asarray(angle))) == pytest.approx(angle, abs=1e-15)


def test_wrap_angle_next_to_minus_pi_is_the_same_angle():
    for a in (-PI, float(np.nextafter(-PI, 0.0)), float(np.nextafter(-PI, -4.0))):
        w = float(wrap(jnp.asarray(a)))
        assert -PI < w <= PI
        assert abs(angle_diff(w, a)) < 1e-15


def test_wrap_angle_vectorised():
    a = jnp.array([-3 * PI, -PI, -0.5, 0.0, 0.5, PI, 3 * PI, 7.0])
    expected = [PI, PI, -0.5, 0.0, 0.5, PI, PI, 7.0 - 2 * PI]
    np.testing.assert_allclose(np.asarray(wrap(a)), expected, atol=1e-14)


# ------------------------------------------------------------------------ rigid-motion invariance


def rigid(pose: np.ndarray, beta: float, shift: np.ndarray) -> np.ndarray:
    c, s = math.cos(beta), math.sin(beta)
    x, y, th = pose
    return np.array([c * x - s * y + shift[0], s * x + c * y + shift[1], th + beta])


@settings(max_examples=100, deadline=None)
@given(poses, poses, offsets, st.floats(-PI, PI), st.tuples(coord, coord).map(np.array))
def test_pair_geometry_rigid_motion_invariance(leader, follower, d, beta, shift):
    assume(sensor_distance(leader, follower, d) > 0.5)
    g0 = geometry(leader, follower, d)
    g1 = geometry(rigid(leader, beta, shift), rigid(follower, beta, shift), d)
    # positions up to 20 m: round-off of the moved coordinates ~ 1e-14 m, |r| > 0.5 m, so
    # l and the angles move by < 1e-13; 1e-10 is far below any real dependence on the frame.
    assert float(g1.l) == pytest.approx(float(g0.l), rel=1e-12, abs=1e-10)
    assert abs(angle_diff(g1.phi, g0.phi)) < 1e-10
    assert abs(angle_diff(g1.psi, g0.psi)) < 1e-10
