"""The conventions of a well-behaved command, through the real console script: --version,
shell completion, help that shows units and no value placeholder on flags."""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest
import typer

import phalanx
from phalanx.cli._commands import app

PHALANX = shutil.which("phalanx")
pytestmark = pytest.mark.skipif(
    PHALANX is None, reason="needs the installed phalanx console script"
)


def phalanx_(*args: str) -> subprocess.CompletedProcess:
    env = {"COLUMNS": "100", "PATH": "/usr/bin:/bin"}
    return subprocess.run([PHALANX, *args], capture_output=True, text=True, timeout=120, env=env)


def test_version():
    out = phalanx_("--version")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == f"phalanx {phalanx.__version__}"


def test_shell_completion_is_offered():
    out = phalanx_("--help")
    assert "--install-completion" in out.stdout and "--show-completion" in out.stdout
    shown = subprocess.run(
        [PHALANX, "--show-completion", "bash"],
        capture_output=True,
        text=True,
        timeout=120,
        env={"PATH": "/usr/bin:/bin", "_TYPER_COMPLETE_TEST_DISABLE_SHELL_DETECTION": "1"},
    )
    assert shown.returncode == 0, shown.stderr
    assert "complete" in shown.stdout and "phalanx" in shown.stdout


# every command's help, once each
COMMANDS = sorted(typer.main.get_command(app).commands)  # type: ignore[attr-defined]


@pytest.fixture(scope="module")
def helps() -> dict[str, str]:
    texts = {}
    for name in COMMANDS:
        out = phalanx_(name, "--help")
        assert out.returncode == 0, (name, out.stderr)
        texts[name] = out.stdout
    return texts


def test_flags_show_no_value_placeholder(helps):
    for name, text in helps.items():
        assert "<bool>" not in text, name


def test_units_in_brackets_survive_in_the_help(helps):
    """Rich markup would eat '[s]'; the help is plain text."""
    assert "Trail length [s]" in helps["animate"]
    assert "[dots/inch]" in helps["run"]
    for name, text in helps.items():
        assert not re.search(r"length \.|\(\s*\)", text), name


def test_every_option_with_a_physical_value_names_its_unit():
    """Options that take a number of seconds, hertz, ... say so in brackets."""
    group = typer.main.get_command(app)
    for name, command in group.commands.items():  # type: ignore[attr-defined]
        for param in command.params:
            if param.param_type_name != "option" or param.is_flag:
                continue
            text = (param.help or "").lower()
            words = r"length|(?<!real)time|resolution|per second"  # "realtime" is a mode
            if re.search(words, text):
                assert re.search(r"\[[^\]]+\]|'t0:t1' in seconds", text), (name, param.name)
