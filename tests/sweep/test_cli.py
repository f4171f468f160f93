"""`phalanx sweep`, `summary` and `validate` through the real console script: --dry-run,
--set, the lock, --json, units in the tables, notes on small cells, every problem listed."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from phalanx.sweep import _store as store

from ._synthetic import gains_file, make_store

PHALANX = str(Path(sys.executable).with_name("phalanx"))


def phalanx(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "200", "EQX_ON_ERROR": "nan"}
    return subprocess.run(
        [PHALANX, *map(str, args)], capture_output=True, text=True, timeout=timeout, env=env
    )


def error_lines(res: subprocess.CompletedProcess) -> list[str]:
    assert "Traceback" not in res.stderr, res.stderr
    return res.stderr.strip().splitlines()


@pytest.mark.slow  # ~10 s: real processes or many figures
def test_dry_run_prints_the_plan_and_writes_nothing(tmp_path):
    out = tmp_path / "new-store"
    res = phalanx("sweep", gains_file(tmp_path, samples=3), "--out", out, "--dry-run",
                  "--set", "sim.t_final=40", "--workers", "2")  # fmt: skip
    assert res.returncode == 0, res.stderr
    text = res.stdout
    assert "6 grid cell(s) x 3 sample(s) = 18 run(s) in 12 chunk(s)" in text
    assert "grid axis controller.k1 (store dim k1): 2.0, 5.0, 10.0" in text
    assert "--set on the base scenario: sim.t_final=40" in text
    # 18 runs x 40 s x 4 followers x 8.75 ms = 25.2 core-seconds, on 2 workers
    assert "estimated time: 13 s on 2 worker(s) (25 core-seconds)" in text
    assert "cost model: 8.75 ms of one core per simulated second and follower" in text
    assert "nothing was run or written" in text
    assert not out.exists()


@pytest.mark.slow
def test_dry_run_of_a_resume_counts_what_is_left_and_refuses_what_run_would(tmp_path):
    out, _ = make_store(tmp_path, samples=3, chunks=[0, 1, 5])  # cell 0, and cell 2's last run
    sweep_file = tmp_path / "gains.toml"
    res = phalanx("sweep", sweep_file, "--out", out, "--dry-run", "--resume")
    assert res.returncode == 0, res.stderr
    assert f"store {out}: resume, 4 of 18 run(s) done, 14 to compute" in res.stdout
    res = phalanx("sweep", sweep_file, "--out", out, "--dry-run")
    (line,) = error_lines(res)
    assert res.returncode == 2 and "already holds a sweep store; add --resume" in line
    res = phalanx("sweep", sweep_file, "--out", out, "--dry-run", "--resume", "--set",
                  "sim.t_final=3")  # fmt: skip
    assert res.returncode == 2 and "cannot resume" in res.stderr and "--set" in res.stderr


@pytest.mark.slow
def test_a_second_process_cannot_write_a_store_in_use(tmp_path):
    out, _ = make_store(tmp_path, samples=2, chunks=[0])
    with store.locked(out):  # this process holds the store, as a running sweep does
        res = phalanx("sweep", tmp_path / "gains.toml", "--out", out, "--resume", "-q",
                      "--workers", "0")  # fmt: skip
    (line,) = error_lines(res)
    assert res.returncode == 2
    assert f"{str(out)!r} is in use by another sweep (pid {os.getpid()} on " in line
    assert store.completed_chunks(out, 1) == {0}  # nothing was written
    assert not (out / store.LOCK_OWNER).exists()  # released with the block


def test_every_problem_of_a_sweep_file_is_printed(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "paper-sine"\nsamples = 0\nchunk_size = 0\nfoo = 1\n')
    res = phalanx("sweep", bad, "--out", tmp_path / "o")
    lines = error_lines(res)
    assert res.returncode == 2 and len(lines) == 3, res.stderr
    assert lines[0].startswith(f"error: {bad}: ")
    assert {line.split(": ")[-2] for line in lines} == {"samples", "chunk_size", "foo"}
    assert not (tmp_path / "o").exists()


@pytest.mark.slow  # ~10 s: real processes or many figures
def test_validate_recognises_a_sweep_file(tmp_path):
    """Needs the validate hook in cli/_commands.py (is_sweep_file / validate_sweep_file)."""
    good = gains_file(tmp_path)
    res = phalanx("validate", good, "paper-sine")
    assert res.returncode == 0, res.stderr
    assert f"{good}: ok" in res.stdout and "paper-sine: ok" in res.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text(good.read_text().replace("samples = 4", "samples = 0").replace(
        "[traces]", 'metrics_t_start = -1\n[traces]'))  # fmt: skip
    res = phalanx("validate", bad)
    assert res.returncode == 2
    # the inserted key lands in the table before [traces]: random.metrics_t_start
    assert f"{bad}: samples:" in res.stderr and "metrics_t_start:" in res.stderr
    assert "robots" not in res.stderr  # no scenario errors about a sweep file


@pytest.mark.slow
def test_summary_prints_units_notes_and_json(tmp_path):
    out, _ = make_store(tmp_path, samples=2)
    res = phalanx("summary", out)
    assert res.returncode == 0, res.stderr
    for unit in ("rms_e1 [m]", "rms_e2 [rad]", "settle_e1 [s]", "a_hat_v_max [m/s]"):
        assert unit in res.stdout, unit  # escaped, not eaten as rich markup
    notes = [ln for ln in res.stdout.splitlines() if ln.startswith("drivers: ")]
    assert len(notes) == 6 and all("2 ok run(s); drivers need at least 3" in n for n in notes)
    assert "no numeric input varies" not in res.stdout
    assert (out / "summary" / "vs_k1.png").is_file()
    res = phalanx("summary", out, "--json", "--format", "svg", "--figures", tmp_path / "f")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)  # stdout is the JSON document only
    assert doc["completed"] == doc["runs"] == 12
    row = doc["table"][0]
    assert row["metric"] == "rms_e1" and row["unit"] == "m" and row["n"] == 2
    assert isinstance(row["mean"], float) and row["ci95_low"] < row["mean"]
    assert len(doc["driver_notes"]) == 6 and doc["strongest_drivers"] == []
    assert "wrote: " in res.stderr and str(tmp_path / "f" / "vs_k1.svg") in doc["written"]
    res = phalanx("summary", out, "--format", "gif")
    (line,) = error_lines(res)
    assert res.returncode == 2 and "figure format must be one of png, pdf, svg" in line


def test_summary_tables_keep_their_units_when_rendered(tmp_path, monkeypatch):
    """rich reads lowercase [m], [rad], [s], [m/s] as markup tags; every cell is escaped."""
    from rich.console import Console

    from phalanx.cli import _sweep
    from phalanx.sweep._summary import summarize_sweep

    out, _ = make_store(tmp_path, samples=2)
    recorder = Console(record=True, width=200, file=io.StringIO())
    monkeypatch.setattr(_sweep, "console", recorder)
    _sweep._print_summary(summarize_sweep(out))
    text = recorder.export_text()
    for unit in ("metric [unit]", "rms_e1 [m]", "rms_e2 [rad]", "settle_e1 [s]",
                 "a_hat_v_max [m/s]", "controller.k1=2.0"):  # fmt: skip
        assert unit in text, unit
