"""compare's findings are derived from the data and the scenario they describe: the gains are
checked against the paper's, ranges collapse when their ends agree, what the data cannot tell
is "undetermined", and no nan is ever printed. Real runs of two short scenarios (a two-robot
one written here with k1 = 10, gamma_v = 1, and paper-sine cut to 2 s); the paper's own 30 s
run is in tests/test_compare.py."""

from __future__ import annotations

import re
import warnings

import pytest

import phalanx as px
from phalanx.analysis._metrics import MetricWarning, analysis_window
from phalanx.analysis._report import findings, metrics_frame

TWO_ROBOTS = """
name = "two-robots"
description = "leader 0, follower 1, sine attack on v only; tuned gains"

[sim]
t_final = 6.0
sample_rate = 50.0

[controller]
kind = "secure"
k1 = 10.0
gamma_v = 1.0

[[robots]]
id = 0
pose = [0.0, 0.0, 0.0]

[[robots]]
id = 1
pose = [-3.0, 2.0, 0.0]

[leader]
robot = 0
v = [{ kind = "constant", value = 0.5 }]

[formation]
l_d = 3.0
[[formation.edges]]
leader = 0
follower = 1
psi_d = "pi/4"

[[attacks]]
transmitter = 0
field = "v"
signal = { kind = "sine", amplitude = 1.0, frequency = 0.1 }
"""


def _compare(scenario):
    with pytest.warns(MetricWarning):  # both runs leave something undetermined (below)
        return px.compare(scenario, ["secure"], figures=False)


@pytest.fixture(scope="module")
def two_robots(tmp_path_factory):
    path = tmp_path_factory.mktemp("scn") / "two.toml"
    path.write_text(TWO_ROBOTS)
    return _compare(px.load_scenario(path))


@pytest.fixture(scope="module")
def two_seconds():
    return _compare(px.load_scenario("paper-sine", set={"sim.t_final": 2}))


def assert_honest(text: str) -> None:
    assert "nan" not in text.lower(), text
    # a range is printed only when its ends differ ("13.3-13.3 x" says nothing)
    for lo, hi in re.findall(r"(\d[\d.e+-]*)-(\d[\d.e+-]*) ", text):
        assert lo != hi, (lo, hi, text)


@pytest.mark.slow  # runs compare twice (about 50 s)
def test_two_robot_findings_name_the_tuned_gains_and_the_missing_attack(two_robots):
    text = two_robots.findings
    assert_honest(text)
    assert "paper's gains" not in text
    assert "k1 = 10, gamma_v = 1 (the paper's: 5, 5)" in text
    assert "1 follower," in text and "second half of a 6 s run" in text
    # omega is not attacked: no ratio, said in words
    assert "no omega link is attacked" in text and "undetermined" in text
    # one value per quantity: no range
    assert re.search(r"max a_hat_v = [\d.]+ m/s against max\|a_v\| = [\d.]+ m/s", text)


@pytest.mark.slow  # runs compare twice (about 50 s)
def test_compare_keeps_the_scenario_s_own_gains_for_its_kind(two_robots):
    scn = two_robots.results["secure"].attrs["scenario"]
    assert "k1 = 10.0" in scn and "gamma_v = 1.0" in scn


@pytest.mark.slow  # runs compare twice (about 50 s)
def test_two_second_findings_do_not_call_one_second_an_oscillation(two_seconds):
    text = two_seconds.findings
    assert_honest(text)
    assert "the paper's gains" in text
    assert "t in [1, 2] s (second half of a 2 s run)" in text
    assert "secure: undetermined, window 1 s too short for a spectrum below 1 Hz" in text
    assert "oscillation" not in text and "chatters" not in text
    assert two_seconds.window == analysis_window(two_seconds.results["secure"])
    assert_honest(two_seconds.report_markdown)
    assert "t in [1, 2] s (second half of a 2 s run)" in two_seconds.report_markdown


@pytest.mark.slow  # runs compare twice (about 50 s)
def test_a_failed_run_is_said_to_have_failed(two_seconds):
    ds = two_seconds.results["secure"]
    cut = ds.sel(time=slice(None, 0.4)).copy()
    cut.attrs.update(status="failed", failure="robot 3: state — is not finite at t = 0.4 s")
    results = {"secure": ds, "dsc-rbfn": cut}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", MetricWarning)
        frame = metrics_frame(results, window=two_seconds.window)
    said = [str(w.message) for w in caught]
    assert any(re.match(r"dsc-rbfn: rms_e1, .* no samples in the window", m) for m in said), said
    assert said == frame.attrs["warnings"]
    text = findings(results, frame)
    assert_honest(text)
    assert "The dsc-rbfn run failed at t = 0.4 s of 2 s (robot 3: state" in text
    assert "dsc-rbfn: undetermined, no samples in the window" in text


def test_the_gains_are_compared_with_the_paper_s_key_by_key():
    import xarray as xr

    from phalanx.analysis._report import _gains

    def gains(*overrides: str) -> str:
        scn = px.load_scenario("paper-sine", list(overrides))
        return _gains(xr.Dataset(attrs={"scenario": scn.to_toml()}))

    assert gains() == "the paper's gains"
    assert gains("controller.eps=2.0") == "eps = 2 (the paper's: 0.5)"
    assert gains("controller.filter_time=[0.02,0.02]", "robots[2].controller={k1=7.0}") == (
        "filter_time = [0.02, 0.02] (the paper's: [0.01, 0.01]); own gains on robots 2"
    )
    assert gains("controller.rbf.width=3.0") == "another RBF layout than the paper's"
    assert gains('controller={kind="kinematic"}') == ""  # not the paper's design: no claim
