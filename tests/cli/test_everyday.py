"""Everyday output of the commands: units in every table, the analysis window in the title
and as an option, --json on stdout with messages on stderr, figure formats. Through the real
console script where the behaviour is the process's (stdout/stderr, exit codes)."""

from __future__ import annotations

import json
import shutil
import subprocess

import pytest

from .helpers import SHORT, TABLE_HEADERS, TABLE_UNITS, invoke

PHALANX = shutil.which("phalanx")
pytestmark = pytest.mark.skipif(
    PHALANX is None, reason="needs the installed phalanx console script"
)


def phalanx_(*args: str, cwd=None) -> subprocess.CompletedProcess:
    env = {"COLUMNS": "100", "PATH": "/usr/bin:/bin", "EQX_ON_ERROR": "nan"}
    return subprocess.run(
        [PHALANX, *args], capture_output=True, text=True, timeout=900, env=env, cwd=cwd
    )


@pytest.fixture(scope="module")
def json_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("json") / "run"
    proc = phalanx_("run", "paper-sine", "--out", str(out), *SHORT, "--window", "0.2:0.5",
                    "--json", "--format", "svg")  # fmt: skip
    return out, proc


def test_run_json_is_the_only_thing_on_stdout(json_run):
    out, proc = json_run
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)  # nothing else on stdout
    assert doc["scenario"] == "paper-sine"
    assert doc["status"] == "ok"
    assert doc["window"] == "t in [0.2, 0.5] s"
    assert [row["robot"] for row in doc["metrics"]] == [1, 2, 3, 4]
    assert {"rms_e1", "max_e1", "rms_e2", "max_e2", "peak_tau", "leader"} <= set(doc["metrics"][0])
    assert all(isinstance(row["rms_e1"], float) for row in doc["metrics"])
    assert doc["solver"]["method"] == "tsit5" and doc["solver"]["steps"] > 0
    assert str(out / "result.nc") in doc["written"]
    assert "nan" not in proc.stdout.lower()  # JSON has no NaN: null


def test_run_writes_the_requested_figure_format(json_run):
    out, _ = json_run
    figures = sorted(out.glob("fig*"))
    assert figures and all(p.suffix == ".svg" for p in figures), figures
    assert b"<svg" in figures[0].read_bytes()[:2000]


@pytest.mark.slow  # ~10 s: real processes or many figures
def test_metrics_json_and_window(json_run):
    out, _ = json_run
    proc = phalanx_("metrics", str(out / "result.nc"), "--json", "--window", "0.1:0.4")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["window"] == "t in [0.1, 0.4] s"
    assert len(doc["metrics"]) == 4
    ids = [row["robot"] for row in doc["metrics"]]
    assert ids == [1, 2, 3, 4]  # ints, as in every table of ids
    assert [row["robot"] for row in doc["extended"]] == [*ids, "mean", "max"]


def test_default_window_of_a_short_run_is_its_second_half_said_in_the_title(json_run):
    out, _ = json_run
    proc = phalanx_("metrics", str(out / "result.nc"))
    assert proc.returncode == 0, proc.stderr
    assert "t in [0.25, 0.5] s (second half of a 0.5 s run)" in proc.stdout
    # what cannot be computed on 0.25 s is said on stderr, not hidden as a table of nan
    assert "warning:" in proc.stderr and "too short for a spectrum" in proc.stderr
    assert "nan" not in proc.stdout.lower()


@pytest.mark.slow  # ~10 s: real processes or many figures
def test_a_window_outside_the_run_is_bad_input(json_run):
    out, _ = json_run
    proc = phalanx_("metrics", str(out / "result.nc"), "--window", "10:20")
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: ") and "10:20" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_every_table_shows_its_units(runner, json_run):
    out, _ = json_run
    result = runner.invoke(
        __import__("phalanx.cli._commands", fromlist=["app"]).app,
        ["metrics", str(out / "result.nc")],
        env={"COLUMNS": "400"},
    )
    assert result.exit_code == 0, result.output
    text = result.stdout
    for header in TABLE_HEADERS:
        assert header in text, header
    for unit in (*TABLE_UNITS, "[m s]", "[rad s^2]", "[s]", "[N^2 m^2 s]", "[N m/s]", "[Hz]"):
        assert unit in text, unit


@pytest.mark.slow  # two compare runs
def test_compare_json_and_units(runner, tmp_path):
    out = tmp_path / "cmp"
    proc = phalanx_("compare", "paper-sine", "--controllers", "secure,dsc-rbfn", "--out",
                    str(out), *SHORT, "--no-figures", "--json", "-q")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert [row["controller"] for row in doc["formation"]] == ["secure", "dsc-rbfn"]
    assert doc["window"].startswith("t in [0.25, 0.5] s")
    assert doc["failed"] == {}
    table = invoke(runner, "compare", "paper-sine", "--controllers", "secure", "--out",
                   str(tmp_path / "cmp2"), *SHORT, "--no-figures", "-q")  # fmt: skip
    assert table.exit_code == 0, table.output
    assert "[m]" in table.stdout and "[rad]" in table.stdout
