"""How a phalanx command's process ends (`_config.exit_process`): as sys.exit would (exit
handlers run, streams flushed, the same status), without Python's slow finalization."""

from __future__ import annotations

import subprocess
import sys

import pytest

SCRIPT = """
import atexit, sys
from phalanx._config import exit_process
atexit.register(lambda: print("handler ran"))
print("buffered output", end="")
sys.stderr.write("to stderr")
exit_process({code})
print("never")
"""


@pytest.mark.parametrize(("code", "status"), [("0", 0), ("None", 0), ("3", 3), ("'bad'", 1)])
def test_exit_process_ends_like_sys_exit(code, status):
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT.format(code=code)], capture_output=True, text=True
    )
    assert proc.returncode == status
    assert proc.stdout == "buffered outputhandler ran\n"
    assert proc.stderr.startswith("to stderr")
    assert ("bad" in proc.stderr) == (status == 1)


CONSOLE = """
import sys

class TornDown:
    def __del__(self):
        print("torn down")

sys.modules["__kept__"] = TornDown()  # freed only by the interpreter's finalization
sys.argv = ["phalanx", *{args!r}]
from phalanx.cli import main
main()
"""


@pytest.mark.parametrize(("args", "status"), [(["--version"], 0), (["run", "nosuch.toml"], 2)])
def test_the_console_script_ends_without_finalization(args, status):
    """`phalanx`'s main ends through exit_process: its output and status as ever, and none of
    the interpreter's teardown (a second or more after a run)."""
    proc = subprocess.run(
        [sys.executable, "-c", CONSOLE.format(args=args)], capture_output=True, text=True
    )
    assert proc.returncode == status
    assert ("phalanx " in proc.stdout) == (status == 0)
    assert ("no such file" in proc.stderr) == (status == 2)
    assert "torn down" not in proc.stdout
