"""Every test of the fleet ends with no process of its own left: none of the processes this
test worker started (and theirs) runs phalanx's fleet module after the test, within
GONE_WITHIN s (a run's children end as it returns; the signal tests' command ends first)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
from _proc import Process, alive, descendants

GONE_WITHIN = 5.0  # [s]


def _fleet_processes() -> set[Process]:
    out = set()
    for pid, start in descendants(os.getpid()):
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")
        except OSError:
            continue
        if b"phalanx.fleet" in cmdline or b"phalanx fleet" in cmdline:
            out.add((pid, start))
    return out


@pytest.fixture(autouse=True)
def no_orphan_after_the_test():
    yield
    if not Path("/proc/self/stat").exists():
        return  # Linux only
    deadline = time.monotonic() + GONE_WITHIN
    while (left := alive(_fleet_processes())) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not left, f"processes left by the test: {sorted(left)}"
