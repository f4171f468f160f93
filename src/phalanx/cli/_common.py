"""What every command shares: the consoles, and one way to fail.

An error phalanx raises on purpose (phalanx.PhalanxError) ends the command with its message on
one line of stderr and its exit code: 2 for input that cannot be used, 1 for a computation that
failed. Bad input never gives a traceback.
"""

from __future__ import annotations

import contextlib
import functools
import sys
import tempfile
import warnings
from collections.abc import Callable, Iterator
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
    """The error as the command prints it: one line, or for a scenario or sweep file every
    problem, one per indented line."""
    if isinstance(exc, ScenarioError):
        return exc.render().replace("\n", "\n       ")
    lines = str(exc).splitlines() or [type(exc).__name__]
    if isinstance(exc, SweepError) and len(lines) > 1:
        return "\n       ".join(lines)
    return " ".join(" ".join(lines).split())


@contextlib.contextmanager
def metric_warnings(shown: tuple[str, ...] | None = None) -> Iterator[None]:
    """Print the MetricWarnings raised inside as "warning: ..." lines on stderr (only those
    about the `shown` metrics, if given); other warnings pass on unchanged."""
    from ..analysis._metrics import MetricWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", MetricWarning)
        yield
    seen: set[str] = set()
    for w in caught:
        if not issubclass(w.category, MetricWarning):
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
            continue
        text = str(w.message)
        if text in seen:  # the same reason from two tables of one command
            continue
        seen.add(text)
        if shown is None or _metric_names(text) & set(shown):
            err_console.print(f"[yellow]warning:[/] {escape(text)}", highlight=False)


def _metric_names(message: str) -> set[str]:
    """The metrics a MetricWarning names: "rms_e1, max_e1 of robot 3: why", possibly after a
    controller's "secure: "."""
    head, _, rest = message.partition(": ")
    if " of " not in head and " " not in head:  # a controller prefix
        head = rest.partition(": ")[0]
    return set(head.split(" of ", 1)[0].split(", "))


def table_text(text: str) -> str:
    """`text` for a rich table: units in brackets ([m], [rad/s]) are not markup tags."""
    return escape(text)


def print_json(payload: object) -> None:
    """`payload` as JSON on stdout (NaN as null: JSON has no NaN), nothing else on stdout."""
    import json
    import math

    def clean(value: object) -> object:
        if isinstance(value, float):
            return value if math.isfinite(value) else None
        if isinstance(value, dict):
            return {str(k): clean(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [clean(v) for v in value]
        if hasattr(value, "item"):  # numpy scalars
            return clean(value.item())
        return value

    sys.stdout.write(json.dumps(clean(payload), indent=2, allow_nan=False) + "\n")


def frame_records(df) -> list[dict]:
    """A pandas DataFrame as JSON-ready rows (column -> value)."""
    return [dict(zip(df.columns, row, strict=True)) for row in df.itertuples(index=False)]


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
