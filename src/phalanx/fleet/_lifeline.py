"""No fleet process outlives the orchestrator that started it (standard library only: it
runs first in a child, before the heavy imports)."""

from __future__ import annotations

import ctypes
import os
import signal
import sys

PARENT = "PHALANX_FLEET_PARENT"  # the orchestrator's pid, in its children's environment


def die_with_parent() -> None:
    """Linux: this process gets SIGTERM when the one that started it ends, however it ends
    (even by SIGKILL): no robot outlives its orchestrator. An orchestrator that ended before
    this was set (the child was still starting) is seen by the parent pid having changed."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
        except OSError:
            pass
    parent = os.environ.get(PARENT)
    if parent is not None and parent.isdigit() and os.getppid() != int(parent):
        os._exit(1)  # orphaned already


def boot_id() -> str:
    """This machine's boot: two processes with the same one share a kernel, so a pid of one
    names a process of the other ("" where there is no such file: not Linux)."""
    try:
        with open("/proc/sys/kernel/random/boot_id") as f:
            return f.read().strip()
    except OSError:
        return ""


def pid_alive(pid: int) -> bool:
    """Whether a process of that pid runs here (a zombie counts as ended)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")
