"""Values in another unit than the key's: warned about with the likely intent, or refused where
the run cannot mean anything (scenario/_plausible.py)."""

from __future__ import annotations

import warnings

import pytest
from typer.testing import CliRunner

import phalanx as px

HARDWARE = {"sim.control_rate": 100, "sim.t_final": 10}


def _warned(changes: dict) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", px.ScenarioWarning)
        px.load_scenario("paper-sine", set=changes)
    return [str(w.message) for w in caught if issubclass(w.category, px.ScenarioWarning)]


@pytest.mark.parametrize(
    ("changes", "said"),
    [
        ({**HARDWARE, "network.delay": 5}, "paper-sine: network.delay: 5 s is a long network "
         "delay; did you mean 5 ms = 0.005 s?"),
        ({"formation.psi_d": 45}, "paper-sine: formation.psi_d: 45 rad is more than a full "
         "turn; did you mean 45 degrees = 0.7854 rad = pi/4?"),
        ({"robot_params.m_b": 30000}, "paper-sine: robot_params.m_b: 30000 kg is over the 1000 "
         "kg of any mobile robot's part; did you mean 30000 g = 30 kg?"),
        ({"sim.sample_rate": 0.01}, "paper-sine: sim.sample_rate: 0.01 Hz is one sample every "
         "100 s; did you mean 100 Hz (a rate, not a period)?"),
    ],
    ids=["delay-in-ms", "angle-in-degrees", "mass-in-grams", "period-as-rate"],
)  # fmt: skip
def test_a_value_in_another_unit_is_warned_with_its_likely_intent(changes, said):
    assert _warned(changes) == [said]


def test_plausible_values_and_the_bundled_scenarios_are_not_warned_about():
    assert _warned({**HARDWARE, "network.delay": 0.05, "formation.psi_d": "pi/4"}) == []
    for name in px.bundled_scenarios():
        with warnings.catch_warnings():
            warnings.simplefilter("error", px.ScenarioWarning)
            px.load_scenario(name)


def test_the_warning_points_at_the_users_line():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", px.ScenarioWarning)
        px.load_scenario("paper-sine", set={"formation.psi_d": 45})
    assert [w.filename for w in caught] == [__file__]


def test_a_delay_as_long_as_the_run_is_refused():
    with pytest.raises(px.ScenarioError) as info:
        px.load_scenario("paper-sine", set={**HARDWARE, "network.delay": 50})
    assert info.value.render() == (
        "paper-sine: network.delay: 50 s is at least the run's 10 s (sim.t_final): no packet "
        "would arrive before the run ends; did you mean 50 ms = 0.05 s?"
    )


def test_the_command_prints_each_warning_once_and_still_runs():
    from phalanx.cli._commands import app

    result = CliRunner().invoke(app, ["validate", "paper-sine", "--set", "formation.psi_d=45"])
    assert result.exit_code == 0
    lines = [line for line in result.stderr.splitlines() if line.startswith("warning:")]
    assert lines == [
        "warning: paper-sine: formation.psi_d: 45 rad is more than a full turn; did you mean "
        "45 degrees = 0.7854 rad = pi/4?"
    ]
