"""A full disk: `phalanx run` ends with one line and exit code 1, says what was kept where, and
leaves an earlier run intact and no partial file.

Where the tests run as root, a real small disk: a tmpfs of 64 KiB (not even the result fits),
of 500 KiB holding an earlier run (the new one does not fit beside it), and of 400 KiB (the
result fits, the figures do not). Elsewhere, or if mounting fails, the same cases run in
process with ENOSPC injected into os.fsync, the last call of every phalanx write before its
rename (io/_atomic.py); each test's name says which way ran.
"""

from __future__ import annotations

import errno
import hashlib
import os
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from .harness import assert_clean, run_cli
from .test_broken_results import shared_run

pytestmark = pytest.mark.timeout(300)

RUN = ("run", "paper-sine", "--set", "sim.t_final=2", "-q")


def _can_mount() -> bool:
    return os.geteuid() == 0 and shutil.which("mount") is not None


@pytest.fixture
def small_disk(tmp_path) -> Iterator:
    """A factory of tmpfs mounts of a given size, unmounted at the end."""
    mounted: list[Path] = []

    def make(size: str) -> Path:
        folder = tmp_path / f"disk-{size}"
        folder.mkdir()
        proc = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
            capture_output=True,
            text=True,
            check=False,
        )
        if proc.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs ({proc.stderr.strip()}); see the injected tests")
        mounted.append(folder)
        return folder

    try:
        yield make
    finally:
        for folder in mounted:
            subprocess.run(["umount", "-l", str(folder)], check=False)


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _leftovers(folder: Path) -> list[str]:
    return [p.name for p in folder.rglob("*") if p.name.endswith(".partial") or "staging" in p.name]


real_disk = pytest.mark.skipif(not _can_mount(), reason="needs root to mount a small tmpfs")


@real_disk
def test_tmpfs_64k_nothing_fits(small_disk, tmp_path):
    out = small_disk("64k") / "run"
    proc = run_cli(*RUN, "--no-figures", "-o", str(out), cwd=tmp_path, timeout=240)
    assert_clean(proc, 1, "no space left on the device; nothing was written to")
    assert "result.nc" in proc.stderr
    assert sorted(p.name for p in out.iterdir()) == []


@real_disk
def test_tmpfs_500k_keeps_the_earlier_run(small_disk, tmp_path_factory, tmp_path):
    out = small_disk("500k") / "run"
    shutil.copytree(shared_run(tmp_path_factory), out)
    before = {p.name: _sha(p) for p in out.iterdir()}
    proc = run_cli(*RUN, "--no-figures", "-o", str(out), cwd=tmp_path, timeout=240)
    assert_clean(proc, 1, "still holds the earlier run, unchanged")
    assert {p.name: _sha(p) for p in out.iterdir()} == before
    assert _leftovers(out) == []
    again = run_cli("metrics", str(out / "result.nc"), cwd=tmp_path)
    assert_clean(again, 0, "")


@real_disk
def test_tmpfs_400k_figures_do_not_fit(small_disk, tmp_path):
    out = small_disk("400k") / "run"
    proc = run_cli(*RUN, "-o", str(out), cwd=tmp_path, timeout=240)
    assert_clean(proc, 1, "no space left on the device; nothing was written to")
    assert ".png" in proc.stderr.splitlines()[-1]
    assert sorted(p.name for p in out.iterdir()) == []


# ---- where no tmpfs can be mounted: the same failure injected in process ----


def _enospc(fd):
    raise OSError(errno.ENOSPC, "No space left on device")


def test_injected_enospc_keeps_the_earlier_run(tmp_path_factory, tmp_path, monkeypatch):
    """In process (typer's CliRunner), ENOSPC from os.fsync; runs wherever the tests run,
    as a check of the injection itself where the real disks above ran too."""
    from typer.testing import CliRunner

    from phalanx.cli._commands import app
    from phalanx.io import _atomic

    out = tmp_path / "run"
    shutil.copytree(shared_run(tmp_path_factory), out)
    before = {p.name: _sha(p) for p in out.iterdir()}
    monkeypatch.setattr(_atomic.os, "fsync", _enospc)
    result = CliRunner().invoke(app, ["metrics", str(out / "result.nc")])
    assert result.exit_code == 0  # reading is unaffected
    from phalanx.io._folder import OutputFolder

    with pytest.raises(Exception, match="no space left on the device") as info:
        with OutputFolder(out, "run") as unit:
            from phalanx.io._atomic import write_text

            write_text(unit.staging / "result.nc", "x" * 1000)
    assert "still holds the earlier run, unchanged" in str(info.value)
    assert str(out / "result.nc") in str(info.value)  # the user's name, not the staged one
    assert {p.name: _sha(p) for p in out.iterdir()} == before
    assert _leftovers(out) == []
