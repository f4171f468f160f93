"""The hardware keys of a scenario file (scenario/_hardware.py): each bad value is one message
that names its key, and a valid table builds the engine object it describes."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

import phalanx as px

SAMPLED = "sim.control_rate=100"


def _problem(*changes: str) -> str:
    with pytest.raises(px.ScenarioError) as info:
        px.load_scenario("paper-sine", list(changes))
    return str(info.value)


@pytest.mark.parametrize(
    ("changes", "key", "words"),
    [
        (['sensors.preset="small-robot"'], "sensors", "needs sim.control_rate"),
        (["network.delay=0.1"], "network", "needs sim.control_rate"),
        (["robots[1].control_offset=0.001"], "robots[1].control_offset", "sim.control_rate"),
        ([SAMPLED, "robots[1].control_offset=0.02"], "robots[1].control_offset", "less than"),
        ([SAMPLED, "network.message_rate=30"], "network.message_rate", "must divide"),
        ([SAMPLED, "network.loss=1.5"], "network.loss", "between 0 and 1"),
        ([SAMPLED, "network.delay=-0.1"], "network.delay", "0"),
        ([SAMPLED, 'network.loss={model="gilbert-elliott", rate=0.2}'], "network.loss.burst",
         "missing"),
        ([SAMPLED, 'sensors.noise={l=0.01, range=2.0}'], "sensors.noise.range", "unknown key"),
        ([SAMPLED, "sensors.encoder_counts=0"], "sensors.encoder_counts", "1"),
        ([SAMPLED, "actuators.torque_limit=0"], "actuators.torque_limit", "greater than 0"),
        ([SAMPLED, "robots[2].sensors={noise={l=-1.0}}"], "robots[2].sensors.noise.l", "0"),
        ([SAMPLED, "robots[0].sensors={noise={l=0.1}}"], "robots[0].sensors", "root leader"),
        ([SAMPLED, "network.links=[{transmitter=3, receiver=1}]"], "network.links[0]",
         "no link"),
        ([SAMPLED, 'sim.plant_solver="tsit5"'], "sim.plant_solver", "rk4"),
    ],
)  # fmt: skip
def test_a_bad_hardware_key_is_named(changes, key, words):
    message = _problem(*changes)
    assert key in message and words in message, message


def test_a_packet_attack_needs_the_sampled_loop_and_a_window():
    base = 'attacks=[{kind="dos", transmitter=0, start=1.0, end=2.0}]'
    assert "needs sim.control_rate" in _problem(base)
    assert "start (3.0) must be before end (2.0)" in _problem(
        SAMPLED, 'attacks=[{kind="replay", transmitter=0, start=3.0, end=2.0, lag=1.0}]'
    )


def test_valid_tables_build_their_models():
    scn = px.load_scenario(
        "paper-sine",
        [
            SAMPLED,
            'sim.control_offsets="staggered"',
            'sensors.preset="small-robot"',
            "robots[2].sensors={noise={l=0.05}}",
            "actuators.torque_limit=40",
            "robots[3].actuators={motor_lag=0.01}",
            "network.delay=0.02",
            "network.links=[{transmitter=0, receiver=2, delay=0.1, message_rate=50}]",
            'attacks=[{kind="replay", transmitter=0, start=1.0, end=2.0, lag=0.5}]',
        ],
    )
    built = px.build(scn)
    hw, slots = built.hardware, {rid: s for s, rid in enumerate(built.follower_ids)}
    assert hw.offsets == pytest.approx([0.0, 0.0025, 0.005, 0.0075])
    assert float(hw.sensors.noise[slots[2], 0]) == 0.05
    assert float(hw.sensors.noise[slots[1], 0]) == 0.01  # the preset's
    assert int(hw.sensors.encoders.counts[0]) == 4096
    np.testing.assert_array_equal(built.loop.actuators.torque_limit, [40.0] * 4)
    lag = np.asarray(built.loop.actuators.lag)
    assert lag[slots[3]] == 0.01 and np.isnan(lag[slots[1]])
    assert float(hw.network.delay[slots[2]]) == 0.1 and float(hw.network.delay[slots[1]]) == 0.02
    assert int(hw.network.every[slots[2]]) == 2
    assert hw.network.kept >= 50  # the replay's 0.5 s at 100 Hz
    # the scenario round-trips through its resolved TOML
    assert px.load_scenario(tomllib.loads(scn.to_toml())) == scn.resolved()


def test_a_control_rate_beyond_this_machine_is_refused_before_the_run():
    scn = px.load_scenario("paper-sine", ["sim.control_rate=1e6"])
    with pytest.raises(px.ScenarioError, match=r"sim.control_rate: 1e\+06 Hz .* sampling events"):
        px.build(scn)


def test_the_command_line_gives_one_line_and_exit_2(tmp_path):
    from tests.cli.helpers import assert_bad_input, invoke
    from typer.testing import CliRunner

    result = invoke(CliRunner(), "run", "paper-sine", "--out", str(tmp_path / "r"),
                    "--set", "network.delay=0.1")  # fmt: skip
    assert_bad_input(result, "network", "needs sim.control_rate")


def test_a_plant_step_beyond_this_machine_is_refused_before_the_run():
    scn = px.load_scenario("paper-sine", ["sim.control_rate=100", "sim.plant_step=1e-9"])
    with pytest.raises(px.ScenarioError, match=r"sim.plant_step: 1e-09 s gives .* plant steps"):
        px.build(scn)


def test_a_packet_buffer_beyond_this_machine_is_refused_before_the_run():
    scn = px.load_scenario(
        "paper-sine",
        ["sim.control_rate=1e4", "sim.t_final=1",
         'attacks=[{kind="replay", transmitter=0, start=0.5, end=1.0, lag=1e6}]'],
    )  # fmt: skip
    with pytest.raises(px.ScenarioError, match=r"attacks: a replay's lag .* packets of history"):
        px.build(scn)


@pytest.mark.parametrize(
    "changes",
    [
        ['sensors.preset="small-robot"'],
        ['sensors.preset="small-robot"', "robots[2].sensors={noise={l=0.05}}"],
        ['sensors.preset="small-robot"', 'robots[3].sensors={preset="ideal"}'],
        ["sensors={noise={l=0.02}}", 'robots[3].sensors={preset="small-robot", quantum={l=0.1}}'],
        ["sensors={encoder_counts=100}", 'robots[3].sensors={preset="ideal"}'],
    ],
)
def test_the_resolved_scenario_writes_the_presets_numbers(tmp_path, changes):
    """scenario.toml of a run says what each follower's sensors were, and builds the same."""
    from phalanx.scenario._load import scenario_to_toml

    scn = px.load_scenario("paper-sine", [SAMPLED, *changes])
    text = scenario_to_toml(scn)
    written = tomllib.loads(text)["sensors"]
    assert set(written["noise"]) == set(written["quantum"]) == {"l", "phi", "theta", "v", "omega"}
    if "small-robot" in changes[0]:
        assert written["noise"]["l"] == 0.01
        # left to the preset where a robot's own preset could mean "no encoders"
        robot_preset = any(c.startswith("robots[") and "preset" in c for c in changes)
        assert written.get("encoder_counts") == (None if robot_preset else 4096)
    path = tmp_path / "resolved.toml"
    path.write_text(text)
    again = px.load_scenario(path)
    a, b = px.build(scn).hardware.sensors, px.build(again).hardware.sensors
    np.testing.assert_array_equal(a.noise, b.noise)
    np.testing.assert_array_equal(a.quantum, b.quantum)
    assert (a.encoders is None) == (b.encoders is None)
    if a.encoders is not None:
        np.testing.assert_array_equal(a.encoders.counts, b.encoders.counts)
    assert scenario_to_toml(again) == text  # resolving is idempotent
