"""`phalanx calibrate` and `phalanx detect` from the command line, the calibration file a
scenario names, and bad detector keys: one line, exit 2."""

from __future__ import annotations

import tomllib

import pytest
from tests.cli.helpers import assert_bad_input, invoke

import phalanx as px
from phalanx.scenario._load import bundled_dir


@pytest.fixture(scope="module")
def runner():
    from typer.testing import CliRunner

    return CliRunner()


ONBOARD = ["--set", "sim.control_rate=100", "--set", "sensors.preset=small-robot"]


def _scenario_with(tmp_path, detector: str, name: str = "mine.toml"):
    text = (bundled_dir() / "paper-sine.toml").read_text()
    text = text.replace("seed = 0\n", "seed = 0\ncontrol_rate = 100.0\n", 1)
    path = tmp_path / name
    path.write_text(text + "\n[detector]\n" + detector + "\n")
    return path


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (
            ["calibrate", "paper-sine", *ONBOARD, "--detector", "cusm"],
            ["'cusm'", "did you mean 'cusum'"],
        ),
        (["calibrate", "paper-sine", *ONBOARD, "--option", "drif=3"], ["drif", "unknown key"]),
        (["calibrate", "paper-sine", *ONBOARD, "--option", "drift=-1"], ["drift", "between"]),
        (["calibrate", "paper-sine", *ONBOARD, "--option", "drift"], ["--option", "key=value"]),
        (["calibrate", "paper-sine", *ONBOARD, "--false-alarms", "1/week"], ["1/week", "N/h"]),
        (["calibrate", "paper-sine", *ONBOARD, "--false-alarms", "-1/h"], ["positive"]),
        (["calibrate", "paper-sine", "--detector", "chi2"], ["sim.control_rate"]),
        (["calibrate", "paper-sine", *ONBOARD, "--runs", "0"], ["--runs"]),
        (["detect", "paper-sine", *ONBOARD, "--detectors", "chi2,cusm"], ["'cusm'", "known"]),
        (["detect", "paper-sine", *ONBOARD, "--option", "cusum.drif=1"], ["drif", "unknown"]),
        (["detect", "paper-sine", *ONBOARD, "--option", "drift=1"], ["KIND.KEY=VALUE"]),
        (["detect", "paper-sine", *ONBOARD, "--attacks", "bias,foo"], ["'foo'", "sine-2.3"]),
        (["detect", "paper-sine", *ONBOARD, "--onset", "500"], ["--onset", "t_final"]),
        (["detect", "paper-sine", *ONBOARD, "--window", "0"], ["--window", "positive"]),
        (["detect", "paper-sine", *ONBOARD, "--runs", "0"], ["--runs 0", "at least one"]),
        (["detect", "paper-sine", *ONBOARD, "--attack-runs", "-1"], ["--attack-runs -1"]),
        (["detect", "paper-sine", *ONBOARD, "--attacks", "sine-abc"], ["'sine-abc'", "Hz"]),
        (["detect", "paper-sine", *ONBOARD, "--detectors", "chi2,chi2"], ["chi2 named twice"]),
        (["detect", "paper-sine", *ONBOARD, "--option", "cusum.floor=0.1"], ["[detector]"]),
        (["detect", "paper-sine", *ONBOARD, "--runs", "1"], ["cannot be measured", "--runs"]),
    ],
    ids=[
        "kind",
        "option-key",
        "option-value",
        "option-form",
        "rate-unit",
        "rate-sign",
        "continuous",
        "runs",
        "detect-kind",
        "detect-option",
        "detect-option-form",
        "attack-kind",
        "onset",
        "window",
        "detect-runs",
        "attack-runs",
        "sine-frequency",
        "duplicate",
        "residual-option",
        "unmeasurable",
    ],
)
def test_bad_detection_arguments_give_one_line_and_exit_2(runner, tmp_path, args, fragments):
    result = invoke(runner, *args, "--out", str(tmp_path / "out"), "--quiet")
    assert_bad_input(result, *fragments)


@pytest.mark.parametrize(
    ("detector", "fragments"),
    [
        (
            'kind = "cusm"\nthreshold = 10',
            ["detector", "unknown kind 'cusm'", "did you mean 'cusum'"],
        ),
        ('kind = "cusum"', ["detector", "threshold", "calibration"]),
        ('kind = "cusum"\nthreshold = 10\ncalibration = "c.toml"', ["one of them"]),
        ('kind = "cusum"\nthreshold = 10\ndrif = 3', ["detector.drif"]),
        ('kind = "cusum"\nthreshold = -1', ["detector.threshold"]),
        ('kind = "windowed-chi2"\nthreshold = 10\nwindow = 0', ["detector.window"]),
        ('kind = "cusum"\ncalibration = "missing.toml"', ["missing.toml", "no such file"]),
    ],
    ids=["kind", "no-threshold", "both", "unknown-key", "threshold", "window", "no-file"],
)
def test_bad_detector_keys_in_a_scenario_give_one_line_and_exit_2(
    runner, tmp_path, detector, fragments
):
    path = _scenario_with(tmp_path, detector)
    result = invoke(runner, "run", str(path), "--set", "sim.t_final=0.5",
                    "--out", str(tmp_path / "out"))  # fmt: skip
    assert_bad_input(result, str(path), *fragments)


def test_a_detector_needs_the_sampled_loop(runner, tmp_path):
    path = _scenario_with(tmp_path, 'kind = "chi2"\nthreshold = 10')
    result = invoke(runner, "validate", str(path), "--set", "sim.control_rate=none")
    assert result.exit_code == 2, result.output


def test_calibrate_writes_the_file_a_scenario_names(runner, tmp_path):
    cal = tmp_path / "cal.toml"
    result = invoke(runner, "calibrate", "paper-sine", *ONBOARD, "--set", "sim.t_final=6",
                    "--detector", "cusum", "--option", "drift=3", "--false-alarms", "10/min",
                    "--runs", "2", "--out", str(cal), "--quiet")  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "threshold" in result.output and str(cal) in result.output.replace("\n", "")
    table = tomllib.loads(cal.read_text())["calibration"]
    assert table["detector"] == "cusum" and table["options"] == {"drift": 3.0}
    assert table["runs"] == 2 and table["alarms"] <= table["false_alarms_per_hour"] * table["hours"]
    assert "--option drift=3" in cal.read_text().splitlines()[0]  # how to make it again
    # a scenario beside it names it by a relative path and gets its threshold
    path = _scenario_with(tmp_path, 'kind = "cusum"\ndrift = 3.0\ncalibration = "cal.toml"')
    built = px.build(px.load_scenario(path))
    assert float(built.hardware.detection.detector.threshold) == pytest.approx(table["threshold"])
    # ... but not with other detector options than it was calibrated with
    other = _scenario_with(tmp_path, 'kind = "cusum"\ndrift = 4.0\ncalibration = "cal.toml"',
                           name="other.toml")  # fmt: skip
    result = invoke(runner, "run", str(other), "--set", "sim.t_final=0.5",
                    "--out", str(tmp_path / "out"))  # fmt: skip
    assert_bad_input(result, "detector.drift", "recalibrate")
    wrong = _scenario_with(tmp_path, 'kind = "chi2"\ncalibration = "cal.toml"', name="w.toml")
    result = invoke(runner, "run", str(wrong), "--out", str(tmp_path / "out"))
    assert_bad_input(result, str(wrong), "calibrates detector 'cusum'")


def test_the_fleet_refuses_a_detector_it_would_not_run():
    scn = px.load_scenario("paper-sine", ["sim.control_rate=100"]).replace(
        {"detector": {"kind": "chi2", "threshold": 10.0}}
    )
    with pytest.raises(px.FleetError, match=r"\[detector\].*phalanx run"):
        px.run_fleet(scn, insecure=True)
