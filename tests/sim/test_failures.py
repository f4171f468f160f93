"""Runs that fail numerically stop early with a Failure naming the robot, the quantity and the
time, and keep only the (finite) samples computed up to then.

All cases use paper-sine over 0.5 s, like tests/test_results.py and tests/test_cli.py, so the
compiled programs are shared: initial poses and l_d are data (no recompilation), only the
speed guard (static) needs a second program.
"""

from __future__ import annotations

import math
import re

import jax
import numpy as np
import pytest

from phalanx.io._results import to_dataset
from phalanx.scenario._build import build
from phalanx.scenario._load import load_scenario
from phalanx.sim._simulate import Failure, integrate, sample_times

T_FINAL = 0.5
GRID = sample_times(T_FINAL, 100.0)

# Robot 1 (facing +x, sensor 0.3 ahead) starts with its sensor point 0.1 m behind the leader at
# the origin and is asked to close to l_d = 1 mm: l falls through min_distance = 0.05 m mid-run.
DRIVEN_IN = ["robots[1].pose=[-0.4, 0.0, 0.0]", "formation.edges[0].l_d=0.001"]
# Robot 1's sensor point starts 0.03 m from the leader: l < min_distance at t = 0.
ON_TOP = ["robots[1].pose=[-0.33, 0.0, 0.0]"]
# Robots 1, 2 renamed 5, 6: failures must name robot ids, not internal indices. (Their order is
# kept, so the attack and disturbance tables, which are static, are unchanged: no recompile.)
RENAMED = [
    "robots[1].id=5",
    "robots[2].id=6",
    "formation.edges[0].follower=5",
    "formation.edges[1].follower=6",
    "formation.edges[2].leader=5",
    "formation.edges[3].leader=6",
    "attacks[2].transmitter=5",
    "attacks[3].transmitter=5",
    "attacks[4].transmitter=6",
    "attacks[5].transmitter=6",
]


def _leaves(record) -> list[tuple[str, np.ndarray]]:
    """(path, array) of every leaf of a Record (its controller signals nested in it)."""
    return [(jax.tree_util.keystr(p), np.asarray(a))
            for p, a in jax.tree_util.tree_leaves_with_path(record)]  # fmt: skip


def run(overrides):
    built = build(load_scenario("paper-sine", [f"sim.t_final={T_FINAL}", *overrides]))
    traj = integrate(
        built.loop, built.y0, built.t_final, built.sample_rate, built.settings, built.guards
    )
    return built, traj


@pytest.fixture(scope="module")
def driven_in():
    return run(DRIVEN_IN)


@pytest.fixture(scope="module")
def diverging():
    return run(["sim.max_speed=0.01"])


def assert_partial(traj, failure: Failure):
    """Only the samples up to the failure time, a prefix of the output grid, all finite."""
    n = traj.ts.shape[0]
    assert 1 <= n < GRID.shape[0]
    np.testing.assert_array_equal(traj.ts, GRID[:n])
    assert traj.ts[-1] <= failure.time
    assert failure.time < GRID[n]  # nothing computed before the failure is dropped
    for name, leaf in _leaves(traj.record):
        assert leaf.shape[0] == n, name
        assert np.all(np.isfinite(leaf)), name


def test_driven_into_the_leader_stops_on_distance(driven_in):
    built, traj = driven_in
    f = traj.failure
    assert f is not None
    assert f.robot == 1  # internal index; robot id 1 in paper-sine
    assert "distance" in f.quantity
    assert 0.1 < f.time < T_FINAL
    msg = f.message(built.robot_ids)
    assert msg.startswith("robot 1: ")
    assert "distance" in msg and "minimum distance" in msg
    assert f"t = {f.time:.4f} s" in msg


def test_driven_into_the_leader_keeps_finite_samples_up_to_the_failure(driven_in):
    built, traj = driven_in
    assert_partial(traj, traj.failure)
    l = traj.record.l[:, 0]  # robot 1's distance to robot 0
    assert l[0] == pytest.approx(0.1)
    assert np.all(np.diff(l) < 0)  # closing in on the leader ...
    assert np.all(l >= built.guards.min_distance)  # ... and stopped before the guard's limit
    assert l[-1] < 0.06


def test_failed_run_as_dataset(driven_in):
    built, traj = driven_in
    ds = to_dataset(built, traj)
    assert ds.attrs["status"] == "failed"
    assert ds.attrs["failure"] == traj.failure.message(built.robot_ids)
    assert ds.sizes["time"] == traj.ts.shape[0]
    assert np.all(np.isfinite(ds.l.sel(robot=[1, 2, 3, 4]).values))


def test_failure_names_the_robot_id_not_its_index():
    built, traj = run(RENAMED + DRIVEN_IN)
    assert built.robot_ids == (0, 5, 6, 3, 4)
    f = traj.failure
    assert f is not None and "distance" in f.quantity
    assert f.robot == 1
    assert f.message(built.robot_ids).startswith("robot 5: ")
    assert to_dataset(built, traj).attrs["failure"].startswith("robot 5: ")


def test_follower_starting_on_top_of_the_leader_stops_at_t0():
    built, traj = run(ON_TOP)
    f = traj.failure
    assert f is not None
    assert f.robot == 1
    assert "distance" in f.quantity
    assert f.time == 0.0
    assert "t = 0.0000 s" in f.message(built.robot_ids)
    assert traj.ts.tolist() == [0.0]


def test_follower_starting_on_top_of_the_leader_keeps_a_finite_initial_sample():
    _, traj = run(ON_TOP)
    assert traj.ts.tolist() == [0.0]
    for name, leaf in _leaves(traj.record):
        assert np.all(np.isfinite(leaf)), name
    assert traj.record.l[0, 0] == pytest.approx(0.03)
    np.testing.assert_allclose(traj.record.pose[0, 1], [-0.33, 0.0, 0.0])


def test_divergence_stops_on_speed(diverging):
    built, traj = diverging
    f = traj.failure
    assert f is not None
    assert f.robot is not None
    assert "velocity" in f.quantity
    assert "speed" in f.reason
    assert 0.0 < f.time < 0.1  # the first steps already exceed 0.01 m/s
    msg = f.message(built.robot_ids)
    assert re.match(r"robot [1-4]: ", msg)
    assert "speed" in msg
    assert f"t = {f.time:.4f} s" in msg


def test_divergence_keeps_finite_samples_up_to_the_failure(diverging):
    built, traj = diverging
    assert_partial(traj, traj.failure)
    # every sample kept is within the guard (the violating state is not a sample)
    assert np.all(np.abs(traj.record.velocity[:, 1:]) <= built.guards.max_speed)
    assert to_dataset(built, traj).attrs["status"] == "failed"


def test_failure_message_format():
    f = Failure(time=1.23456, robot=2, quantity="leader-follower distance l", reason="too close")
    tail = "leader-follower distance l — too close at t = 1.2346 s"
    assert f.message((10, 11, 12)) == f"robot 12: {tail}"
    assert f.message() == f"robot 2: {tail}"
    anonymous = Failure(time=0.5, robot=None, quantity="solver", reason="failed")
    assert anonymous.message((0, 1, 2)) == "solver — failed at t = 0.5000 s"
    assert math.isfinite(f.time)
