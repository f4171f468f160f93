"""`phalanx run` on bad input and numerical failures: one clear line, exit 2 (bad input) or 1
(a run that stopped, whose samples are still written), never a traceback; one real subprocess."""

from __future__ import annotations

import subprocess
import sys

import pytest

from phalanx.io._results import load
from phalanx.scenario._load import bundled_dir

from .helpers import (
    SHORT,
    assert_bad_input,
    invoke,
)


# --------------------------------------------------------------------- run: bad input
@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (["paper-sin"], ["paper-sin", "unknown scenario", "did you mean 'paper-sine'"]),
        (["paper-sine", "--set", "sim.t_finl=0.5"], ["sim.t_finl", "did you mean 't_final'"]),
        (["paper-sine", "--set", "controller.k1=fast"], ["controller.k1", "valid number"]),
        (["paper-sine", "--set", "robots[0].pose=[0, 0]"], ["robots[0].pose", "at least 3"]),
        (["paper-sine", "--set", "sim.t_final=-1"], ["sim.t_final", "greater than 0"]),
        (["paper-sine", "--set", "controller.k1"], ["--set expects key=value", "controller.k1"]),
        (["paper-sine", "--set", "formation.edges[7].l_d=1"], ["formation.edges[7]", "range"]),
    ],
    ids=[
        "unknown-name",
        "unknown-key",
        "wrong-type",
        "wrong-length",
        "non-positive",
        "no-equals",
        "bad-index",
    ],
)
def test_run_bad_input(runner, tmp_path, args, fragments):
    out = tmp_path / "out"
    result = invoke(runner, "run", *args, "--out", str(out))
    assert_bad_input(result, *fragments)
    assert not out.exists()  # nothing is written for a scenario that does not load


def test_run_bad_file_names_the_file(runner, tmp_path):
    path = tmp_path / "mine.toml"
    text = (bundled_dir() / "paper-sine.toml").read_text().replace("k2 = 5.0", "k2 = nan")
    path.write_text(text)
    result = invoke(runner, "run", str(path), "--out", str(tmp_path / "out"))
    assert_bad_input(result, f"{path}: controller.k2", "finite")


def test_run_output_folder_under_a_regular_file(runner, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    target = blocker / "out"
    result = invoke(runner, "run", "paper-sine", "--out", str(target), *SHORT)
    assert_bad_input(result, "output folder", str(target), "not writable")


def test_run_output_folder_is_a_regular_file(runner, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("keep me")
    result = invoke(runner, "run", "paper-sine", "--out", str(blocker), *SHORT)
    assert_bad_input(result, "output folder", str(blocker))
    assert blocker.read_text() == "keep me"


def test_bad_input_in_a_real_process_has_no_traceback(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "phalanx.cli",
            "run",
            "paper-sin",
            "--set",
            "sim.t_final=0.5",
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "paper-sin" in lines[0] and "did you mean 'paper-sine'" in lines[0]
    assert proc.stdout == ""


# --------------------------------------------------------------------- run: numerical failure
@pytest.fixture(scope="module")
def failed_run(runner, tmp_path_factory):
    out = tmp_path_factory.mktemp("failed") / "out"
    result = invoke(
        runner, "run", "paper-sine", "--out", str(out), *SHORT, "--set", "sim.max_speed=0.01", "-q"
    )
    return out, result


def test_numerical_failure_still_writes_a_failed_result(failed_run):
    out, _ = failed_run
    ds = load(out / "result.nc")
    assert ds.attrs["status"] == "failed"
    failure = ds.attrs["failure"]
    assert failure.startswith("robot ")
    assert "speed" in failure
    assert "at t = 0.0010 s" in failure
    assert ds.sizes["time"] >= 1
    assert ds.time.values[-1] <= 0.001
    assert (out / "scenario.toml").is_file()


def test_numerical_failure_exits_1_naming_robot_quantity_time(failed_run):
    _, result = failed_run
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.exit_code == 1
    assert "Traceback" not in result.output
    message = result.stderr.strip().splitlines()[-1]
    assert message.startswith("error: paper-sine: run stopped")
    assert "robot " in message and "speed" in message and "t = 0.0010 s" in message
    assert "result.nc" in message
