"""Run the real console script the way a user does and check what the user sees.

Every robustness case goes through `run_cli` and `assert_clean`: a clean failure has the
expected exit code, the expected fragment in its message, no Python traceback, and never the
CLI's internal-error guard (exit 70), which is reserved for defects.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

PHALANX = str(Path(sys.executable).with_name("phalanx"))  # the installed console script
INTERNAL_ERROR_EXIT = 70


@dataclass(frozen=True)
class Case:
    """One row of a fault table: what is run, what must come out, what must be on disk."""

    id: str
    args: tuple[str, ...]
    exit_code: int
    message: str  # a fragment of stderr (case-sensitive)
    timeout: float = 120.0
    must_exist: tuple[str, ...] = field(default_factory=tuple)  # paths relative to cwd
    must_not_exist: tuple[str, ...] = field(default_factory=tuple)


def run_cli(
    *args: str,
    cwd: Path,
    timeout: float = 120.0,
    env: dict[str, str] | None = None,
) -> subprocess.CompletedProcess[str]:
    """`phalanx *args` in `cwd` as a fresh process, killed (and the test failed) after
    `timeout` seconds."""
    full_env = {**os.environ, "COLUMNS": "200", "NO_COLOR": "1", **(env or {})}
    return subprocess.run(
        [PHALANX, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=full_env,
        check=False,
    )


def assert_clean(proc: subprocess.CompletedProcess[str], exit_code: int, message: str) -> None:
    """The process ended the way a user may see a failure end."""
    out = proc.stdout + proc.stderr
    assert "Traceback (most recent call last)" not in out, out
    assert proc.returncode != INTERNAL_ERROR_EXIT and "internal error" not in out, out
    assert proc.returncode == exit_code, (proc.returncode, out)
    assert message in proc.stderr, (message, proc.stderr)


def run_case(case: Case, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run one table row in `cwd` and check its exit, message and files."""
    proc = run_cli(*case.args, cwd=cwd, timeout=case.timeout)
    assert_clean(proc, case.exit_code, case.message)
    for rel in case.must_exist:
        assert (cwd / rel).exists(), f"{case.id}: {rel} is missing"
    for rel in case.must_not_exist:
        assert not (cwd / rel).exists(), f"{case.id}: {rel} should not exist"
    return proc
