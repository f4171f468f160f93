"""The CLI's global guard: an exception that escapes a command is a defect, reported on one
line ("internal error (a bug in phalanx)") with the log file that holds its traceback, exit code
70. The rest of tests/robustness/ asserts (harness.assert_clean) that no case reaches it; here
the guard itself is made to fire, in process, on typer apps of its own and on phalanx's app.
"""

from __future__ import annotations

import errno
import re
import signal
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from phalanx.cli._commands import app
from phalanx.cli._common import EXIT_INTERNAL_ERROR, fail, reports_errors
from phalanx.io._interrupt import Interrupted

pytestmark = pytest.mark.timeout(60)

LOG = re.compile(r"full traceback in (\S+\.log)$")


def _app(body) -> typer.Typer:
    """A typer app whose command `go` is guarded the way every phalanx command is."""
    guarded = typer.Typer(pretty_exceptions_enable=False)

    @guarded.command()
    @reports_errors
    def go() -> None:
        body()

    @guarded.command()
    def other() -> None:  # two commands: `go` is then a subcommand, as phalanx's are
        pass

    return guarded


def _invoke(guarded: typer.Typer, *args: str, env: dict[str, str] | None = None):
    return CliRunner().invoke(guarded, list(args) or ["go"], env=env)


def test_an_escaping_exception_is_an_internal_error_with_a_log(tmp_path):
    def body():
        raise RuntimeError("something phalanx did not expect\nsecond line")

    result = _invoke(_app(body), env={"XDG_STATE_HOME": str(tmp_path)})
    assert result.exit_code == EXIT_INTERNAL_ERROR, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(
        "error: internal error (a bug in phalanx): RuntimeError: something phalanx did not "
        "expect second line; full traceback in "
    ), lines[0]
    log = Path(LOG.search(lines[0]).group(1))
    assert log.parent == tmp_path / "phalanx" and log.is_file()
    text = log.read_text()
    assert "Traceback (most recent call last)" in text and "RuntimeError" in text
    assert "Traceback" not in result.stdout + result.stderr


def test_the_log_falls_back_to_the_temp_dir(tmp_path, monkeypatch):
    blocked = tmp_path / "state"
    blocked.write_text("a file where the state folder would be")
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)  # re-read TMPDIR

    def body():
        raise KeyError("k")

    result = _invoke(_app(body), env={"XDG_STATE_HOME": str(blocked)})
    assert result.exit_code == EXIT_INTERNAL_ERROR
    log = Path(LOG.search(result.stderr.strip()).group(1))
    assert log.parent == tmp_path and log.is_file()


@pytest.mark.parametrize(
    ("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGHUP, 129)]
)
def test_a_signal_is_an_interrupt_not_a_defect(signum, code):
    def body():
        raise Interrupted(signum, "what was kept")

    result = _invoke(_app(body))
    assert result.exit_code == code
    assert result.stderr.strip().endswith("; what was kept"), result.stderr
    assert "internal error" not in result.stderr


def test_a_plain_ctrl_c_is_an_interrupt():
    def body():
        raise KeyboardInterrupt

    result = _invoke(_app(body))
    assert result.exit_code == 130
    assert "interrupted by Ctrl-C (SIGINT)" in result.stderr


def test_typer_exits_and_phalanx_errors_pass_through():
    def exits():
        raise typer.Exit(3)

    def fails():
        raise fail("bad input")

    assert _invoke(_app(exits)).exit_code == 3
    result = _invoke(_app(fails))
    assert result.exit_code == 2 and result.stderr.strip() == "error: bad input"


def test_a_full_disk_nobody_caught_is_exit_1_not_a_defect():
    def body():
        raise OSError(errno.ENOSPC, "No space left on device", "/somewhere/file")

    result = _invoke(_app(body))
    assert result.exit_code == 1
    assert result.stderr.strip() == "error: no space left on the device writing /somewhere/file"


def test_every_phalanx_command_is_guarded():
    """The sweep commands (cli/_sweep.py) too: each registered callback is reports_errors'."""
    names = []
    for info in app.registered_commands:
        callback = info.callback
        assert callback is not None and hasattr(callback, "__wrapped__"), info.name
        assert callback.__code__ is reports_errors(lambda: None).__code__, info.name
        names.append(info.name or callback.__name__)
    assert {"run", "compare", "animate", "plot", "metrics", "sweep", "summary", "replay"} <= set(
        names
    )


def test_a_bug_inside_a_phalanx_command_reaches_the_guard(monkeypatch, tmp_path):
    """Through phalanx's own app: a reader that breaks in a way nobody foresaw."""
    import phalanx.io._check

    def broken(path):
        raise ZeroDivisionError("injected")

    monkeypatch.setattr(phalanx.io._check, "check_file", broken)
    result = CliRunner().invoke(
        app, ["metrics", str(tmp_path / "r.nc")], env={"XDG_STATE_HOME": str(tmp_path)}
    )
    assert result.exit_code == EXIT_INTERNAL_ERROR, result.output
    assert "internal error (a bug in phalanx): ZeroDivisionError: injected" in result.stderr
    assert list((tmp_path / "phalanx").glob("internal-error-*.log"))


def test_main_guards_what_escapes_outside_a_command(monkeypatch, tmp_path, capsys):
    """main() is the last guard: here an unguarded command stands for typer's own machinery."""
    import sys

    import phalanx.cli._commands as commands

    bare = typer.Typer(pretty_exceptions_enable=False)

    @bare.command()
    def go() -> None:
        raise ValueError("outside every command's guard")

    import phalanx._config as config

    def ends(code):  # the process would end here (os._exit); the test process goes on
        raise SystemExit(code)

    monkeypatch.setattr(commands, "app", bare)
    monkeypatch.setattr(config, "exit_process", ends)
    monkeypatch.setattr(sys, "argv", ["phalanx"])
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))
    with pytest.raises(SystemExit) as exit_info:
        commands.main()
    assert exit_info.value.code == EXIT_INTERNAL_ERROR
    err = capsys.readouterr().err
    assert "internal error (a bug in phalanx): ValueError: outside every command's guard" in err
