"""The safety filter in the closed loop: forward invariance of its barriers (continuous and
sampled-data), a filter that never acts changes nothing, the clearances and the contacts."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import phalanx as px
from phalanx.scenario._load import validate_scenario

BASE = {
    "name": "safety-test",
    "sim": {"t_final": 12.0, "sample_rate": 50.0},
    "robots": [
        {"id": 0, "pose": [0.0, 0.0, 0.0], "radius": 0.5},
        {"id": 1, "pose": [-3.0, 1.0, 0.0], "radius": 0.5},
        {"id": 2, "pose": [-3.0, -1.0, 0.0], "radius": 0.5},
    ],
    "leader": {"robot": 0, "v": [{"kind": "constant", "value": 0.5}]},
    # the followers' desired places are 1.77 m apart, their barrier's distance 1.65 m: the
    # attacks below push them into each other and into the obstacles
    "formation": {"l_d": 3.0, "sensor_offset": 0.3,
                  "edges": [{"leader": 0, "follower": 1, "psi_d": 0.3},
                            {"leader": 0, "follower": 2, "psi_d": -0.3}]},
    "obstacles": [{"kind": "circle", "center": [2.0, -2.2], "radius": 0.6},
                  {"kind": "wall", "points": [[0.0, 3.0], [6.0, 2.0]]}],
    "safety": {"kind": "barrier"},
}  # fmt: skip

# The bounds the runs below keep on the barrier h [m^2]. Continuous: the filter's condition
# holds exactly, so h >= 0 up to the integration error; run at rtol 1e-9, atol 1e-12 (at the
# default rtol 1e-6 the least h seen was -1.1e-4). Sampled: the continuous-time condition
# applied with a zero-order hold over 10 ms periods (the least h seen at 100 Hz: -1.6e-3, a
# gap of 0.5 mm; the margin of 5 cm keeps the bodies apart).
CONTINUOUS_TOL = 1e-6
SAMPLED_TOL = 5e-3
TIGHT = {"sim.rtol": 1e-9, "sim.atol": 1e-12}


def scenario(changes=None, drop=()):
    data = {k: v for k, v in BASE.items() if k not in drop}
    scn = validate_scenario(data, "safety-test")
    return scn.replace(changes) if changes else scn


def run(scn):
    return px.simulate(scn)


# robot 1 starts at rest where every barrier holds (h > 0 and h' = 0: inside the safe set of
# the high-order condition): its point ahead at least 1.75 m from robot 2's (> 1.65 m, the
# radii, look-aheads and margin)
_f = dict(allow_subnormal=False)
poses = st.tuples(st.floats(-4.5, -2.5, **_f), st.floats(0.9, 1.5, **_f),
                  st.floats(-0.5, 0.5, **_f))  # fmt: skip
attacks = st.tuples(st.floats(-0.4, 0.4, **_f), st.floats(0.05, 1.0, **_f))


def _attacked(y1, attack, rate=None):
    (x, y, th), (amp, freq) = y1, attack
    changes = {
        "robots[1].pose": [x, y, th],
        "attacks": [{"transmitter": 0, "field": "v",
                     "signal": {"kind": "sine", "amplitude": amp, "frequency": freq}},
                    {"transmitter": 0, "field": "omega",
                     "signal": {"kind": "sine", "amplitude": 2 * amp, "frequency": freq}}],
    }  # fmt: skip
    changes.update(TIGHT if rate is None else {"sim.control_rate": rate})
    return scenario(changes)


def _check_invariant(ds, tol):
    """The barriers hold wherever the filter found a torque that satisfies every row (an
    infeasible QP, two rows that contradict each other, is the one way out: docs/safety.md)."""
    assert float(ds.filter_infeasible.max()) == 0.0
    barrier = ds.barrier.sel(robot=[1, 2]).values
    assert np.all(np.isfinite(barrier))
    assert barrier.min() >= -tol, barrier.min()
    df = px.safety_metrics(ds)
    assert df.collisions.sum() == 0, px.collisions(ds)
    assert df.min_distance.min() >= 0.0


@pytest.mark.slow
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(y1=poses, attack=attacks)
def test_barriers_stay_nonnegative_under_bounded_attacks(y1, attack):
    _check_invariant(run(_attacked(y1, attack)), CONTINUOUS_TOL)


@pytest.mark.slow
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(y1=poses, attack=attacks)
def test_barriers_stay_nonnegative_at_the_sampled_rate(y1, attack):
    _check_invariant(run(_attacked(y1, attack, rate=100.0)), SAMPLED_TOL)


SAME_PLACE = {"formation.edges": [{"leader": 0, "follower": 1}, {"leader": 0, "follower": 2}]}


def test_without_the_filter_the_followers_collide():
    ds = run(scenario(SAME_PLACE, drop=("safety",)))  # both asked for the same place
    events = px.collisions(ds)
    assert any(c.robot == 1 and c.other == "2" for c in events)
    assert px.safety_metrics(ds).time_unsafe.loc[1] > 0.0


@pytest.mark.parametrize("rate", [None, 100.0])
def test_a_filter_that_never_acts_changes_nothing(rate):
    """Obstacles far away and followers far apart: every row slack, the QP returns the
    controller's torque itself, so the runs agree to rounding (bound: 1e-12 relative)."""
    far = {"formation.edges": [{"leader": 0, "follower": 1, "psi_d": 0.6},
                               {"leader": 0, "follower": 2, "psi_d": -0.6}],
           "robots[1].pose": [-3.0, 2.0, 0.0], "robots[2].pose": [-3.0, -2.0, 0.0],
           "obstacles": [{"kind": "circle", "center": [50.0, 50.0], "radius": 1.0}],
           "sim.t_final": 3.0}  # fmt: skip
    if rate is not None:
        far["sim.control_rate"] = rate
    on = run(scenario(far))
    off = run(scenario(far).replace({"safety": None}))
    assert float(on.filter_active.max()) == 0.0
    assert float(on.filter_effort.max()) == 0.0
    for name in ("x", "y", "theta", "e1", "e2", "tau"):
        a, b = on[name].values, off[name].values
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12, equal_nan=True), name


def test_clearances_match_geometry_by_hand():
    ds = run(scenario({"sim.t_final": 0.2}, drop=("safety",)))
    first = ds.isel(time=0)
    # robots 1 and 2: 2 m apart, radii 0.5 + 0.5
    assert np.isclose(float(first.clearance_robots.sel(robot=1)), 1.0)
    assert int(first.nearest_robot.sel(robot=1)) == 2
    # the root to the disc at (2, -2.2) of radius 0.6: sqrt(4 + 4.84) - 0.6 - 0.5
    assert np.isclose(float(first.clearance_obstacles.sel(robot=0)), np.hypot(2, 2.2) - 1.1)
    # robot 1 at (-3, 1) to the wall from (0, 3) to (6, 2): its end (0, 3) is nearest
    assert np.isclose(float(first.clearance_obstacles.sel(robot=1)), np.hypot(3, 2) - 0.5)
    assert int(first.nearest_obstacle.sel(robot=1)) == 1


def test_a_link_out_of_range_delivers_nothing():
    scn = scenario({"sim.t_final": 1.0, "sim.control_rate": 100.0, "network": {"range": 2.5}},
                   drop=("safety",))  # fmt: skip
    ds = run(scn)
    last = ds.isel(time=-1)
    # both followers start sqrt(10) = 3.16 m from the leader: beyond 2.5 m, every packet lost
    assert float(last.packets_sent.sel(robot=1)) > 50
    assert float(last.packets_lost.sel(robot=1)) == float(last.packets_sent.sel(robot=1))
    assert float(ds.out_of_range.sel(robot=1).min()) == 1.0  # out of range throughout
    df = px.safety_metrics(ds)
    assert df.link_breaks.loc[1] == 1 and df.time_out_of_range.loc[1] > 0.9
    near = run(scn.replace({"network.range": 10.0}))
    assert float(near.isel(time=-1).packets_lost.sel(robot=1)) == 0.0
    assert float(near.out_of_range.max()) == 0.0
    assert px.safety_metrics(near).link_breaks.loc[1] == 0


def test_a_moving_obstacle_is_kept_off():
    ramp = {"kind": "ramp", "slope": -0.9, "start": 0.0}
    moving = {"obstacles": [{"kind": "circle", "center": [6.0, 6.0], "radius": 0.8,
                             "motion": {"y": [ramp]}}]}  # fmt: skip
    ds = run(scenario({**moving, **TIGHT, "sim.t_final": 8.0}))
    _check_invariant(ds, CONTINUOUS_TOL)
    assert float(ds.filter_active.max()) > 0.0  # it came through the formation
