"""What every command shares: the consoles, and one way to fail.

An error phalanx raises on purpose (phalanx.PhalanxError) ends the command with its message on
one line of stderr and its exit code: 2 for input that cannot be used, 1 for a computation that
failed. Bad input never gives a traceback.
"""

from __future__ import annotations

import functools
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import ParamSpec, TypeVar

import typer
from rich.console import Console
from rich.markup import escape

from .._errors import PhalanxError, ScenarioError, SweepError

console = Console(soft_wrap=True)
err_console = Console(stderr=True, soft_wrap=True)

EXIT_BAD_INPUT = 2
EXIT_NUMERICAL_FAILURE = 1

P = ParamSpec("P")
R = TypeVar("R")


def fail(message: str, code: int = EXIT_BAD_INPUT) -> typer.Exit:
    """Print `message` as one error line and return the Exit to raise."""
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False)
    return typer.Exit(code)


def one_line(exc: PhalanxError) -> str:
    """The error as the one line the command prints: a scenario's problems joined, a sweep
    file's first problem with the count of the others."""
    if isinstance(exc, ScenarioError):
        return exc.render().replace("\n", "\n       ")
    lines = str(exc).splitlines() or [type(exc).__name__]
    if isinstance(exc, SweepError) and len(lines) > 1:
        return f"{lines[0]} (and {len(lines) - 1} more problem(s))"
    return " ".join(" ".join(lines).split())


def reports_errors(command: Callable[P, R]) -> Callable[P, R]:
    """A command whose PhalanxErrors end it with one line and the error's exit code."""

    @functools.wraps(command)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return command(*args, **kwargs)
        except PhalanxError as exc:
            raise fail(one_line(exc), exc.exit_code) from None

    return wrapper


def writable_dir(path: Path) -> Path:
    """`path`, created if missing; a one-line error if it cannot be written."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".phalanx-write-test"):
            pass
    except OSError as exc:
        raise fail(f"output folder {str(path)!r} is not writable: {exc.strerror or exc}") from None
    return path
