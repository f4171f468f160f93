"""Extreme but well-typed values, parser oddities and text a result file cannot hold, refused in
the process (validation, or the pre-run cost estimate of `build`) with the key named: the
many cases that need no console script of their own (tests/robustness/test_extreme_values.py
runs the representative ones through it)."""

from __future__ import annotations

import math

import pytest

import phalanx as px
from phalanx.sim import _cost

pytestmark = pytest.mark.timeout(300)

HUGE_INT = 2**70  # beyond 64 bits

# (--set overrides, key path of the problem, fragment of its message): refused by validation
# fmt: off
VALIDATION = [
    (["sim.t_final=1e308"], "sim.t_final", "between 1e-09 and 1e+12 s"),
    (["sim.t_final=1e-320"], "sim.t_final", "subnormal"),
    (["sim.t_final=nan"], "sim.t_final", "finite"),
    (["sim.t_final=inf"], "sim.t_final", "finite"),
    (["sim.sample_rate=1e308"], "sim.sample_rate", "between"),
    (["sim.sample_rate=5e-324"], "sim.sample_rate", "subnormal"),
    (["sim.dt=1e-320"], "sim.dt", "subnormal"),
    (["sim.dt=1e-12"], "sim.dt", "between 1e-09"),
    (["sim.rtol=1e-300"], "sim.rtol", "between 1e-14 and 1"),
    (["sim.atol=1e308"], "sim.atol", "between"),
    ([f"sim.max_steps={HUGE_INT}"], "sim.max_steps", "less than or equal to 1000000000"),
    ([f"sim.seed={HUGE_INT}"], "sim.seed", "less than or equal to 9223372036854775807"),
    ([f"robots[0].id={HUGE_INT}"], "robots[0].id", "less than or equal to 2147483647"),
    ([f"formation.edges[0].leader={HUGE_INT}"], "formation.edges[0].leader", "2147483647"),
    ([f"attacks[0].transmitter={HUGE_INT}"], "attacks[0].transmitter", "2147483647"),
    (["sim.min_distance=1e-320"], "sim.min_distance", "subnormal"),
    (["sim.max_speed=1e308"], "sim.max_speed", "between"),
    (["sim.max_position=1e308"], "sim.max_position", "between"),
    (["robot_params.R=1e-320"], "robot_params.R", "subnormal"),
    (["robot_params.R=1e-9"], "robot_params.R", "between 1e-06 and 1e+06 m"),
    (["robot_params.m_b=1e308"], "robot_params.m_b", "between 1e-06 and 1e+09 kg"),
    (["robot_params.J_c=1e-300"], "robot_params.J_c", "between 1e-12"),
    (["robot_params.d1=1e300"], "robot_params.d1", "between 0 and 1e+12"),
    (["robots[1].params.m_w=1e-320"], "robots[1].params.m_w", "subnormal"),
    (['robot_params.m_b={dist="uniform", low=1.0, high=1e300}'], "robot_params.m_b", "must lie"),
    (['robot_params.m_b={dist="normal", mean=30.0, std=1e308}'], "robot_params.m_b", "std"),
    (['robot_params.m_b={dist="normal", mean=1e300, std=1.0}'], "robot_params.m_b", "mean"),
    (["controller.rbf.width=1e-320"], "controller.rbf.width", "subnormal"),
    (["controller.rbf.width=1e300"], "controller.rbf.width", "between"),
    (["controller.filter_time=[1e-320, 0.01]"], "controller.filter_time[0]", "subnormal"),
    (["controller.filter_time=[1e-12, 0.01]"], "controller.filter_time[0]", "between"),
    (["controller.k1=1e308"], "controller.k1", "between 1e-09 and 1e+09"),
    (["controller.eps=1e-320"], "controller.eps", "subnormal"),
    (["robots[1].controller.sigma_1=1e-320"], "robots[1].controller.sigma_1", "subnormal"),
    (["controller.kind=sliding-mode", "controller.rho_v=1e308"], "controller.rho_v", "between"),
    (['plant={kind="kinematic", v_max=1e308}'], "plant.v_max", "between"),
    (["formation.l_d=1e-320"], "formation.l_d", "subnormal"),
    (["formation.sensor_offset=1e308"], "formation.sensor_offset", "between"),
    (['formation.l_d={from=3.0, to=4.0, start=1e300, end=1e301}'], "formation.l_d.start",
     "between -1e+12 and 1e+12 s"),
    (["robots[1].pose=[1e-320, 0.0, 0.0]"], "robots[1].pose[0]", "subnormal"),
    (['attacks[0].signal={kind="pulse_train", amplitude=1.0, period=1e-320, width=1e-321}'],
     "attacks[0].signal.period", "subnormal"),
    (['attacks[0].signal={kind="pulse_train", amplitude=1.0, period=1.0, width=0.5, '
      'start=-1e308}'], "attacks[0].signal.start", "between"),
    (['attacks[0].signal={kind="random", bound=1.0, cutoff=1e308}'], "attacks[0].signal.cutoff",
     "between 1e-12 and 1e+09 Hz"),
    (['attacks[0].signal={kind="random", bound=1e308, cutoff=1.0}'], "attacks[0].signal.bound",
     "between"),
    (['attacks[0].signal={kind="sine", amplitude=1.0, frequency=1e308}'],
     "attacks[0].signal.frequency", "between 0 and 1e+09 Hz"),
    (['attacks[0].signal={kind="sine", amplitude=1e-320, frequency=1.0}'],
     "attacks[0].signal.amplitude", "subnormal"),
    (['attacks[0].signal={kind="multisine", amplitudes=[1.0], frequencies=[1e300], phases=[0.0]}'],
     "attacks[0].signal.frequencies[0]", "between"),
    (['attacks[0].signal={kind="pulses", times=[1e300], values=[1.0]}'],
     "attacks[0].signal.times[0]", "between"),
    (['name="a\\u0000b"'], "name", "NUL"),
    (['description="x\\u0000"'], "description", "NUL"),
]
# fmt: on


@pytest.mark.parametrize(("sets", "key", "fragment"), VALIDATION, ids=[c[1] for c in VALIDATION])
def test_extreme_value_is_refused_with_its_key_and_range(sets, key, fragment):
    with pytest.raises(px.ScenarioError) as info:
        px.load_scenario("paper-sine", set=sets)
    at_key = [p.message for p in info.value.problems if p.path == key]
    assert at_key, info.value.render()
    assert any(fragment in m for m in at_key), (fragment, at_key)
    assert all(line.startswith("paper-sine: ") for line in info.value.render().splitlines())
    assert len(info.value.problems) <= 6, info.value.render()  # a short list, not 1000 lines


def test_a_long_value_is_shown_shortened():
    with pytest.raises(px.ScenarioError) as info:
        px.load_scenario("paper-sine", set=["sim.t_final=" + "9" * 400])
    (line,) = info.value.render().splitlines()
    assert "sim.t_final" in line and len(line) < 200


def test_lone_surrogate_and_nul_from_python_are_refused_with_the_key():
    with pytest.raises(px.ScenarioError, match=r"name: contains '\\ud800', a lone surrogate"):
        px.load_scenario("paper-sine", set={"name": "a\ud800b"})
    with pytest.raises(px.ScenarioError, match=r"robots\[1\]\.controller: the key"):
        px.load_scenario("paper-sine", set={"robots[1].controller": {"k\x001": 1.0}})
    scn = px.load_scenario("paper-sine")
    with pytest.raises(px.ScenarioError, match=r"attacks\[0\]\.signal\.kind: contains a NUL"):
        scn.replace({"attacks[0].signal.kind": "sine\x00"})


def test_an_integer_of_5000_digits_is_one_line(tmp_path):
    with pytest.raises(px.ScenarioError, match=r"--set sim.seed: holds a number that cannot be"):
        px.load_scenario("paper-sine", set=["sim.seed=" + "1" * 5000])
    path = tmp_path / "digits.toml"
    path.write_text("name = 'x'\nseed = " + "1" * 5000 + "\n")
    with pytest.raises(px.ScenarioError) as info:
        px.load_scenario(str(path))
    assert info.value.render().startswith(f"{path}: holds a number that cannot be read")


def test_nesting_beyond_the_limit_is_one_line(tmp_path):
    deep = "[" * 1000 + "]" * 1000
    path = tmp_path / "deep.toml"
    path.write_text(f"extra = {deep}\n")
    with pytest.raises(px.ScenarioError) as info:
        px.load_scenario(str(path))
    assert info.value.render() == f"{path}: arrays or tables are nested more than 64 levels deep"
    with pytest.raises(px.ScenarioError, match=r"--set name: arrays or tables are nested"):
        px.load_scenario("paper-sine", set=[f"name={deep}"])
    nested: list = []
    for _ in range(200):
        nested = [nested]
    with pytest.raises(px.ScenarioError, match="nested more than 64"):
        px.load_scenario("paper-sine", set={"name": nested})


def test_random_cutoff_of_1e308_in_a_file_is_one_line_naming_the_file(tmp_path):
    n = len(px.load_scenario("paper-sine").attacks)
    path = tmp_path / "mine.toml"
    path.write_text(
        px.load_scenario("paper-sine").to_toml()
        + '\n[[attacks]]\ntransmitter = 0\nfield = "v"\n'
        + 'signal = { kind = "random", bound = 1.0, cutoff = 1e308, components = 1000 }\n'
    )
    with pytest.raises(px.ScenarioError) as info:
        px.load_scenario(str(path))
    assert info.value.render().splitlines() == [
        f"{path}: attacks[{n}].signal.cutoff: must be between 1e-12 and 1e+09 Hz (got 1e+308)"
    ]


# (--set overrides, key path, fragment): valid key by key, refused by the pre-run estimate
# fmt: off
COST = [
    (["sim.t_final=1e9"], "sim.t_final", "1e+11 output samples"),
    (["sim.t_final=1e12"], "sim.t_final", "output samples"),
    (["sim.sample_rate=1e9"], "sim.sample_rate", "in one integration chunk"),
    (["sim.t_final=1e4", "sim.sample_rate=1e6"], "sim.sample_rate", "output samples"),
    (["sim.solver=rk4", "sim.dt=1e-9"], "sim.dt", "8e+10 solver steps"),
    (["sim.solver=euler", "sim.dt=1e-6"], "sim.dt", "above sim.max_steps = 2000000"),
    (["controller.filter_time=[1e-9, 0.01]"], "controller.filter_time", "solver steps"),
    (["robots[2].controller.filter_time=[0.01, 1e-9]"], "robots[2].controller.filter_time",
     "solver steps"),
    (["controller.filter_time=[1e-6, 0.01]", "sim.max_steps=1000"], "sim.max_steps",
     "in one integration chunk"),
    (['attacks[0].signal={kind="pulse_train", amplitude=1.0, period=1e-3, width=1e-4}'],
     "attacks[0].signal.period", "integration chunks"),
    (['attacks[0].signal={kind="pulse_train", amplitude=1.0, period=1e-9, width=5e-10}'],
     "attacks[0].signal.width", "between"),  # refused by its range first
    (['attacks[0].signal={kind="sine", amplitude=1.0, frequency=1e8}'],
     "attacks[0].signal.frequency", "1e+08 Hz oscillation"),
    (['attacks[0].signal={kind="random", bound=1.0, cutoff=1e8}'], "attacks[0].signal.cutoff",
     "solver steps"),
]
# fmt: on


@pytest.mark.parametrize(("sets", "key", "fragment"), COST, ids=[c[1] for c in COST])
def test_what_cannot_finish_is_refused_before_it_starts(sets, key, fragment):
    with pytest.raises(px.ScenarioError) as info:
        px.build(px.load_scenario("paper-sine", set=sets))
    at_key = [p.message for p in info.value.problems if p.path == key]
    assert at_key, info.value.render()
    assert any(fragment in m for m in at_key), (fragment, at_key)


def test_a_refused_run_is_refused_by_validate_of_a_sweep_base_too():
    """A sweep run refused by the estimate is one 'invalid' run, not a crash (build raises
    ScenarioError, which the sweep records)."""
    with pytest.raises(px.ScenarioError):
        px.build(px.load_scenario("tree-20", set=["sim.t_final=1e7"]))


@pytest.mark.parametrize("name", sorted(px.bundled_scenarios()))
def test_every_bundled_scenario_fits(name):
    from phalanx.scenario._build import check_cost
    from phalanx.sim._simulate import plan_chunks, sample_times

    built = px.build(px.load_scenario(name))
    cost = check_cost(built)
    ts = sample_times(built.t_final, built.sample_rate)
    chunks = plan_chunks(ts, built.loop.discontinuities(), built.settings.segment)
    assert len(ts) <= cost.samples <= len(ts) + 1  # the estimate's bounds are tight
    assert len(chunks) <= cost.chunks <= 3 * len(chunks) + 8  # an upper bound (shared edges)
    assert max(len(c.samples) for c in chunks) <= cost.chunk_samples
    assert cost.peak_bytes < 2**30


def test_estimate_never_overflows():
    demand = _cost.Demand(
        t_final=1e308, sample_rate=1e308, n_robots=5, n_followers=4, state_floats=6000,
        solver="rk4", dt=5e-324, max_steps=10**30, segment=4.0,
        jumps=(("attacks[0].signal.period", 1e308),),
        time_scales=(_cost.TimeScale("controller.filter_time", 1e-300, 1e308, "tau"),),
    )  # fmt: skip
    cost = _cost.estimate(demand)
    assert math.isinf(cost.samples) and math.isinf(cost.min_steps)
    keys = {k for k, _ in _cost.problems(demand, memory=24 * 2**30)}
    assert {"sim.sample_rate", "attacks[0].signal.period", "sim.dt"} <= keys
    assert "inf" in _cost.size(math.inf) or "TiB" in _cost.size(1e300)
