"""resolve(): parameter distributions, random signals and waypoint paths become plain numbers,
deterministically (seeded by sim.seed and what is drawn), idempotently, and the resolved TOML
reloads to the same scenario."""

from __future__ import annotations

import math

import numpy as np
import pytest

from phalanx.robots._leader import waypoint_problems, waypoint_profile
from phalanx.scenario._load import load_scenario, resolve, scenario_to_toml
from phalanx.scenario._schema import NormalDist, UniformDist

SCN = "uncertain-random"


def params_of(scn, robot_id):
    return next(r for r in scn.robots if r.id == robot_id).params


def test_resolved_scenario_has_plain_numbers_only():
    res = resolve(load_scenario(SCN))
    for r in res.robots:
        assert not any(isinstance(v, UniformDist | NormalDist) for v in r.params.__dict__.values())
    assert not any(
        isinstance(v, UniformDist | NormalDist) for v in res.robot_params.__dict__.values()
    )
    assert res.leader.path is None and res.leader.v and res.leader.omega
    kinds = [a.signal.kind for a in res.attacks]
    assert kinds == ["multisine", "multisine", "pulse_train"]
    assert "dist =" not in scenario_to_toml(res) and '"random"' not in scenario_to_toml(res)


def test_resolve_is_deterministic_idempotent_and_round_trips(tmp_path):
    scn = load_scenario(SCN)
    res = resolve(scn)
    assert resolve(scn) == res
    assert resolve(res) is res
    path = tmp_path / "resolved.toml"
    path.write_text(scenario_to_toml(scn))
    assert load_scenario(str(path)) == res
    assert scenario_to_toml(load_scenario(str(path))) == path.read_text()


def test_draws_depend_on_seed_robot_and_parameter_only():
    a = resolve(load_scenario(SCN))
    b = resolve(load_scenario(SCN, ["sim.seed=7"]))
    assert params_of(a, 1).m_b != params_of(b, 1).m_b
    # another robot (id 9, following robot 4) does not change the others' draws
    more = load_scenario(
        SCN,
        ["robots[4].id=9", "formation.edges[3].follower=9", "disturbances[0].robots=[3, 9]"],
    )
    c = resolve(more)
    for rid in (1, 2, 3):
        assert params_of(c, rid) == params_of(a, rid)
    # different robots and parameters get different draws
    assert params_of(a, 1).m_b != params_of(a, 2).m_b
    assert params_of(a, 1).d1 != params_of(a, 1).d2


def test_draws_respect_the_distributions():
    res = resolve(load_scenario(SCN))
    for rid in (1, 2, 3, 4):
        p = params_of(res, rid)
        assert 24.0 <= p.m_b <= 36.0 and 4.0 <= p.d1 <= 6.0 and p.J_c > 0.0
    assert params_of(res, 1).m_w is not None and params_of(res, 2).m_w is None
    assert res.robot_params.m_b == 30.0  # the scenario-wide entry becomes the centre


def test_truncated_normal_is_positive_and_seeded():
    over = ["robot_params.J_c={dist='normal', mean=0.5, std=2.0}"]
    for seed in range(20):
        res = resolve(load_scenario(SCN, [*over, f"sim.seed={seed}"]))
        assert all(params_of(res, rid).J_c > 0.0 for rid in (1, 2, 3, 4))


def test_random_signal_is_bounded_band_limited_and_seeded_by_its_index():
    scn = load_scenario(SCN)
    res = resolve(scn)
    sig = res.attacks[0].signal
    assert len(sig.amplitudes) == 8
    assert math.isclose(sum(sig.amplitudes), 0.8, rel_tol=1e-12)
    assert all(0.0 <= f <= 0.2 for f in sig.frequencies)
    assert res.attacks[1].signal.start == 10.0
    assert res.attacks[1].signal.amplitudes != sig.amplitudes[:8]
    # removing the pulse-train attack (index 2) does not change attacks 0 and 1
    fewer = resolve(
        load_scenario(SCN, ["attacks=[]"]).model_copy(update={"attacks": scn.attacks[:2]})
    )
    assert fewer.attacks[:2] == res.attacks[:2]


# ------------------------------------------------------------------------- waypoint geometry
def unicycle_flow(pose, v, omega, dt):
    """Exact solution of eq. (2) for constant (v, omega) over dt."""
    x, y, th = pose
    if omega == 0.0:
        return np.array([x + v * dt * math.cos(th), y + v * dt * math.sin(th), th])
    th1 = th + omega * dt
    r = v / omega
    return np.array(
        [x + r * (math.sin(th1) - math.sin(th)), y - r * (math.cos(th1) - math.cos(th)), th1]
    )


@pytest.mark.parametrize(
    "points",
    [
        [[0.0, 0.0], [12.0, 0.0], [20.0, 8.0], [20.0, 40.0]],
        [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0], [0.0, 25.0]],
        [[1.0, 2.0], [5.0, 2.0], [9.0, 2.0], [3.0, -6.0]],  # a collinear point, a sharp turn
    ],
)
def test_waypoint_profile_drives_through_the_points(points):
    speed, radius = 0.4, 1.5
    assert waypoint_problems(points, radius) == []
    arcs, arrival = waypoint_profile(points, speed, radius)
    d = np.subtract(points[1], points[0])
    pose = np.array([*points[0], math.atan2(d[1], d[0])])
    t = 0.0
    for arc in [*arcs, None]:
        t_next = arrival if arc is None else arc.start
        pose = unicycle_flow(pose, speed, 0.0, t_next - t)
        if arc is not None:
            pose = unicycle_flow(pose, speed, arc.omega, arc.end - arc.start)
            t = arc.end
    np.testing.assert_allclose(pose[:2], points[-1], atol=1e-9)
    d = np.subtract(points[-1], points[-2])
    assert abs(math.remainder(pose[2] - math.atan2(d[1], d[0]), 2 * math.pi)) < 1e-12

    # one arc per waypoint where the path turns (none at the collinear point)
    def cross(a, b):
        return a[0] * b[1] - a[1] * b[0]

    p = np.asarray(points)
    assert len(arcs) == sum(
        1 for k in range(1, len(p) - 1) if cross(p[k] - p[k - 1], p[k + 1] - p[k])
    )
