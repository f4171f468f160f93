"""Closed-loop properties of scenarios (short runs, fixed-step RK4 so that the step sequence does
not depend on the state's magnitude; one program structure per test, compiled once):

- a rigid motion of the world (every initial pose rotated and translated; the leader's velocity
  profile is frame-independent) leaves the formation errors e1, e2 unchanged;
- attacks of zero amplitude give the same bits as no attacks at all.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phalanx.scenario._build import build
from phalanx.scenario._load import load_scenario
from phalanx.sim._simulate import integrate

SHORT = ["sim.t_final=2.0", "sim.solver=rk4", "sim.dt=1e-3", "sim.sample_rate=50"]


def errors(overrides: list[str]) -> tuple[np.ndarray, np.ndarray]:
    built = build(load_scenario("paper-sine", [*SHORT, *overrides]))
    traj = integrate(
        built.loop, built.y0, built.t_final, built.sample_rate, built.settings, built.guards
    )
    assert traj.failure is None
    return np.asarray(traj.record.e1), np.asarray(traj.record.e2)


def moved_poses(angle: float, dx: float, dy: float) -> list[str]:
    scn = load_scenario("paper-sine")
    c, s = math.cos(angle), math.sin(angle)

    def normal(v: float) -> float:  # a sum that cancels to a subnormal is 0 (see @given)
        return 0.0 if abs(v) < 1e-300 else v

    out = []
    for k, r in enumerate(scn.robots):
        x, y, th = r.pose
        px_, py_ = normal(c * x - s * y + dx), normal(s * x + c * y + dy)
        out.append(f"robots[{k}].pose=[{px_!r}, {py_!r}, {normal(th + angle)!r}]")
    return out


CLEAN = ["attacks=[]"]
E1, E2 = None, None


@pytest.mark.slow
@settings(max_examples=3, deadline=None)
@given(  # no subnormal offsets: a scenario refuses a subnormal pose (one line, by design)
    st.floats(-math.pi, math.pi, allow_subnormal=False),
    st.floats(-100.0, 100.0, allow_subnormal=False),
    st.floats(-100.0, 100.0, allow_subnormal=False),
)
def test_rigid_motion_of_the_world_leaves_the_errors_unchanged(angle, dx, dy):
    global E1, E2
    if E1 is None:
        E1, E2 = errors(CLEAN)
    e1, e2 = errors([*CLEAN, *moved_poses(angle, dx, dy)])
    np.testing.assert_allclose(e1, E1, rtol=0, atol=1e-9)
    np.testing.assert_allclose(e2, E2, rtol=0, atol=1e-9)
    assert np.max(np.abs(E1)) > 0.1  # the errors are not trivially zero


@pytest.mark.slow
def test_zero_amplitude_attacks_give_the_same_bits_as_no_attacks():
    zero = [
        f"attacks[{k}].signal.amplitude=0.0"
        for k in range(len(load_scenario("paper-sine").attacks))
    ]
    e1_zero, e2_zero = errors(zero)
    e1, e2 = errors(CLEAN)
    assert np.array_equal(e1_zero, e1) and np.array_equal(e2_zero, e2)
