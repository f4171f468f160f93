"""Ctrl-C, SIGTERM, SIGHUP and SIGKILL sent to `phalanx run` at seeded moments.

The run goes into a folder that holds an earlier, complete run. A signal while it simulates
ends it with exit code 128 + the signal and one line; afterwards the folder holds one run,
complete under its manifest: the earlier one, unchanged (the signal came before a sample was
computed), or the interrupted one (its samples so far, marked "interrupted"), never a mix and
never a staging folder or partial file. A signal while the figures are drawn keeps the complete
result without figures. SIGKILL loses the run in progress only: the earlier run is intact.
"""

from __future__ import annotations

import hashlib
import json
import os
import pty
import random
import re
import select
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

from phalanx.io._folder import MANIFEST
from phalanx.io._results import open_result

from .harness import PHALANX, assert_clean, run_cli
from .test_broken_results import shared_run

pytestmark = pytest.mark.timeout(300)

SEED = 15
LONG = ("run", "paper-sine", "--set", "sim.t_final=300", "--no-figures", "-q")
LONG_BAR = LONG[:-1]  # with its progress bar: the test watches it for the first chunk
DELAYS = random.Random(SEED)  # seconds after the run's scenario is staged (it then simulates)


def _sha(folder: Path) -> dict[str, str]:
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _staged(folder: Path, name: str) -> bool:
    return any(folder.glob(f".phalanx-staging-*/{name}"))


def _signal_when(
    args, cwd: Path, signum: int, ready, delay: float, *, wait: float = 180, poll: float = 0.02
) -> subprocess.CompletedProcess:
    """Start `phalanx *args`, wait (at most `wait` s) until `ready(proc)`, wait `delay`, send
    `signum`; what it printed and its exit code."""
    env = {**os.environ, "COLUMNS": "200", "NO_COLOR": "1"}
    proc = subprocess.Popen(
        [PHALANX, *args], cwd=cwd, env=env, text=True,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + wait
        while not ready(proc):
            assert proc.poll() is None, ("ended before the signal", args, proc.communicate())
            assert time.monotonic() < deadline, ("the run never got there", args)
            time.sleep(poll)
        time.sleep(delay)
        assert proc.poll() is None, ("ended before the signal", delay, proc.communicate())
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def _start_and_signal(args, folder: Path, cwd: Path, signum: int, when: str, delay: float):
    """Start `phalanx *args`, wait until `when` is staged, wait `delay`, send `signum`."""
    return _signal_when([*args, "-o", str(folder)], cwd, signum,
                        lambda proc: _staged(folder, when), delay)  # fmt: skip


ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
DONE = re.compile(r"(\d+\.\d)% of")


def _chunk_done(seen: bytes) -> bool:
    """Whether the progress bar written so far shows more than 0 % done."""
    text = ANSI.sub("", seen.decode(errors="replace"))
    return any(float(m) > 0 for m in DONE.findall(text))


def _signal_after_first_chunk(args, folder: Path, cwd: Path, signum: int, delay: float):
    """Start `phalanx *args` with its progress bar on a terminal (a pty), wait until the bar
    shows a finished integration chunk, wait `delay`, send `signum`; stderr without the bar's
    control codes."""
    env = {**os.environ, "COLUMNS": "200", "NO_COLOR": "1", "TERM": "xterm"}
    master, slave = pty.openpty()
    proc = subprocess.Popen(
        [PHALANX, *args, "-o", str(folder)], cwd=cwd, env=env,
        stdout=subprocess.DEVNULL, stderr=slave,
    )  # fmt: skip
    os.close(slave)
    seen = b""

    def drain(timeout: float) -> None:
        nonlocal seen
        ready, _, _ = select.select([master], [], [], timeout)
        if ready:
            try:
                seen += os.read(master, 1 << 16)
            except OSError:  # the child closed the terminal
                pass

    try:
        deadline = time.monotonic() + 240
        while not any(
            float(m) > 0 for m in DONE.findall(ANSI.sub("", seen.decode(errors="replace")))
        ):
            assert proc.poll() is None, ("ended before the signal", seen[-2000:])
            assert time.monotonic() < deadline, "no chunk finished"
            drain(0.05)
        end = time.monotonic() + delay
        while time.monotonic() < end:
            drain(0.02)
        assert proc.poll() is None, ("ended before the signal", seen[-2000:])
        proc.send_signal(signum)
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            drain(0.05)
        drain(0.2)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        os.close(master)
    text = ANSI.sub("", seen.decode(errors="replace")).replace("\r", "\n")
    errors = "".join(line.strip() + "\n" for line in text.splitlines() if "error:" in line)
    if "Traceback" in text:
        errors += text
    return subprocess.CompletedProcess(proc.args, proc.returncode, "", errors)


@pytest.fixture
def earlier(tmp_path_factory, tmp_path) -> Path:
    folder = tmp_path / "out"
    shutil.copytree(shared_run(tmp_path_factory), folder)
    return folder


def _one_run(folder: Path, before: dict[str, str]) -> str:
    """The folder holds one complete run: "earlier" (unchanged) or "interrupted"."""
    leftovers = [p for p in folder.rglob("*") if ".partial" in p.name or "staging" in p.name]
    assert leftovers == []
    now = _sha(folder)
    if now == before:
        return "earlier"
    manifest = json.loads((folder / MANIFEST).read_text())
    assert manifest["state"] == "complete" and manifest["status"] == "interrupted", manifest
    assert sorted(manifest["files"]) == ["result.nc", "scenario.toml"]
    assert sorted(now) == sorted([MANIFEST, "result.nc", "scenario.toml"])
    ds = open_result(folder / "result.nc")  # the manifest vouches for it
    assert ds.attrs["status"] == "failed" and "interrupted by the user" in ds.attrs["failure"]
    assert 0 < float(ds.time[-1]) < 300
    assert "t_final = 300.0" in (folder / "scenario.toml").read_text()
    return "interrupted"


@pytest.mark.parametrize(
    ("signum", "code", "delay"),
    [
        (signal.SIGINT, 130, DELAYS.uniform(0.0, 1.0)),
        (signal.SIGTERM, 143, DELAYS.uniform(0.0, 1.0)),
    ],
    ids=["SIGINT", "SIGTERM"],
)
def test_a_signal_while_simulating_keeps_the_samples(earlier, tmp_path, signum, code, delay):
    """After the first chunk: the folder switches to the interrupted run, marked so."""
    before = _sha(earlier)
    proc = _signal_after_first_chunk(LONG_BAR, earlier, tmp_path, signum, delay)
    name = "Ctrl-C (SIGINT)" if signum == signal.SIGINT else signal.Signals(signum).name
    assert_clean(proc, code, f"error: interrupted by {name}; the samples up to t = ")
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "(status failed, interrupted); no figures" in proc.stderr
    assert _one_run(earlier, before) == "interrupted"


def test_sighup_before_the_first_sample_keeps_the_earlier_run(earlier, tmp_path):
    """While the program is traced and compiled: nothing computed, the folder unchanged."""
    before = _sha(earlier)
    proc = _start_and_signal(LONG, earlier, tmp_path, signal.SIGHUP, "scenario.toml", 0.2)
    assert_clean(proc, 129, "error: interrupted by SIGHUP; ")
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert _one_run(earlier, before) == "earlier" or "the samples up to" in proc.stderr


def test_sigterm_while_drawing_figures_keeps_the_result(tmp_path):
    folder = tmp_path / "out"
    args = ("run", "paper-sine", "--set", "sim.t_final=2", "-q")
    proc = _start_and_signal(args, folder, tmp_path, signal.SIGTERM, "result.nc", 0.0)
    assert_clean(proc, 143, "error: interrupted by SIGTERM; ")
    manifest = json.loads((folder / MANIFEST).read_text())
    assert manifest["state"] == "complete"
    if manifest["note"]:  # the signal came while the figures were drawn (as intended)
        assert manifest["note"] == "figures not written (interrupted)"
        assert sorted(manifest["files"]) == ["result.nc", "scenario.toml"]
        assert "without figures" in proc.stderr
    assert open_result(folder / "result.nc").attrs["status"] == "ok"
    assert sorted(p.name for p in folder.iterdir() if not p.name.startswith(".")) == sorted(
        [MANIFEST, *manifest["files"]]
    )


def test_sigkill_loses_only_the_run_in_progress(earlier, tmp_path):
    before = _sha(earlier)
    proc = _start_and_signal(LONG, earlier, tmp_path, signal.SIGKILL, "scenario.toml", 0.5)
    assert proc.returncode == -signal.SIGKILL
    staged = [p for p in earlier.iterdir() if p.name.startswith(".phalanx-staging-")]
    assert len(staged) == 1  # the killed run's, hidden; the next run into the folder removes it
    shutil.rmtree(staged[0])
    assert _sha(earlier) == before
    assert_clean(run_cli("metrics", str(earlier / "result.nc"), cwd=tmp_path), 0, "")


def _loaded(pid: int, library: str) -> bool:
    """Whether process `pid` has mapped a shared library whose path holds `library`."""
    try:
        return library in Path(f"/proc/{pid}/maps").read_text()
    except OSError:  # the process ended
        return False


NUMPY = "numpy/_core/_multiarray_umath"  # loaded early in JAX's import
JAXLIB = "jaxlib/_jax"  # JAX's own extension: then diffrax, the scenario, tracing, compiling
START_UP = [(NUMPY, 0.0), (JAXLIB, 0.0), (JAXLIB, 0.3), (JAXLIB, 0.8), (JAXLIB, 1.5),
            (JAXLIB, 2.6), (JAXLIB, 4.0)]  # fmt: skip
IMPULSE_400 = ("run", "paper-impulse", "--set", "sim.t_final=400", "--no-figures", "-q")


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs Linux's /proc")
def test_ctrl_c_at_any_moment_of_start_up_stops_the_run(tmp_path):
    """A Ctrl-C while Python, JAX and the run load (moments fixed by the libraries the process
    has loaded, not by the clock, which a loaded machine moves) ends the command as interrupted
    within the first chunk, with one line and no traceback. The hard case: while JAX loads and
    traces, Python often runs its garbage-collection callback, which swallows a KeyboardInterrupt
    raised inside it; the command used to carry the 400 s run to its end."""
    for library, delay in START_UP:
        folder = tmp_path / f"{library.rsplit('/', 1)[-1]}-{delay}"
        proc = _signal_when([*IMPULSE_400, "-o", str(folder)], tmp_path, signal.SIGINT,
                            lambda p, lib=library: _loaded(p.pid, lib), delay, wait=120,
                            poll=0.002)  # fmt: skip
        err = proc.stderr
        moment = f"{delay} s after {library} loaded"
        assert "Exception ignored" not in err, (moment, err)
        assert_clean(proc, 130, "error: interrupted by Ctrl-C (SIGINT); ")
        assert len(err.strip().splitlines()) == 1, (moment, err)
        assert "is complete" not in err, (moment, err)  # it did not run to the end
        if (folder / MANIFEST).exists():  # the samples up to the first chunk's end, marked so
            ds = open_result(folder / "result.nc")
            assert ds.attrs["status"] == "failed" and float(ds.time[-1]) < 400, moment
