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


def pid_space() -> str:
    """Where this process's pid means something: the kernel's boot id and the pid namespace.
    Two processes with the same one name each other by pid (a container on the same kernel
    has another namespace). "" where there is no /proc (not Linux)."""
    try:
        with open("/proc/sys/kernel/random/boot_id") as f:
            boot = f.read().strip()
        return f"{boot}/{os.readlink('/proc/self/ns/pid')}"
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
