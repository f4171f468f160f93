"""What every command shares: the consoles, and one way to fail.

An error phalanx raises on purpose (phalanx.PhalanxError) ends the command with its message on
one line of stderr and its exit code: 2 for input that cannot be used, 1 for a computation that
failed or an output that could not be written. Bad input never gives a traceback.

Every command runs inside `reports_errors`, the guard: Ctrl-C, SIGTERM and SIGHUP end it with
one line saying what was kept and exit code 128 + the signal (130, 143, 129); any other
exception that escapes is a defect of phalanx, reported as "internal error" on one line with
the path of a log file that holds the traceback, exit code 70 (EX_SOFTWARE of sysexits.h).
The robustness suite (tests/robustness/) asserts that none of its cases reaches it.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import functools
import os
import signal
import sys
import tempfile
import traceback
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import ParamSpec, TypeVar

import click
import typer
from rich.console import Console
from rich.markup import escape

from .._errors import PhalanxError, ScenarioError, SweepError
from ..io._interrupt import Interrupted, received, signals_as_interrupts

console = Console(soft_wrap=True)
err_console = Console(stderr=True, soft_wrap=True)

EXIT_BAD_INPUT = 2
EXIT_NUMERICAL_FAILURE = 1
EXIT_INTERNAL_ERROR = 70  # sysexits.h EX_SOFTWARE: a defect, never bad input
EXIT_BROKEN_PIPE = 128 + 13  # what a shell reports for a process killed by SIGPIPE

P = ParamSpec("P")
R = TypeVar("R")


class _Said:
    """Whether the command printed its error line (main() adds one where typer did not)."""

    error = False


said = _Said()


def fail(message: str, code: int = EXIT_BAD_INPUT) -> typer.Exit:
    """Print `message` as one error line and return the Exit to raise."""
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False)
    said.error = True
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


def say_warning(text: str) -> None:
    """One "warning: TEXT" line on stderr (TEXT printed as it is, never read as markup)."""
    err_console.print(f"[yellow]warning:[/] {escape(text)}", highlight=False)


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
            say_warning(text)


@contextlib.contextmanager
def scenario_warnings() -> Iterator[None]:
    """Print each ScenarioWarning raised inside (a value most likely in another unit) as one
    "warning: ..." line on stderr, once, as it comes; other warnings pass on unchanged."""
    from .._warnings import ScenarioWarning

    said: set[str] = set()
    with warnings.catch_warnings():
        warnings.simplefilter("always", ScenarioWarning)
        show_others = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            if not issubclass(category, ScenarioWarning):
                show_others(message, category, filename, lineno, file, line)
            elif str(message) not in said:
                said.add(str(message))
                say_warning(str(message))

        warnings.showwarning = show
        yield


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


class _Kept:
    """What an interrupt of the running command keeps, in words (set as the command goes)."""

    text = ""


_kept = _Kept()


def on_interrupt(text: str) -> None:
    """Say what an interrupt from now on leaves on disk (e.g. "runs/latest is unchanged")."""
    _kept.text = text


def reports_errors(command: Callable[P, R]) -> Callable[P, R]:
    """The guard of a command (module docstring): PhalanxErrors end it with one line and the
    error's exit code, signals with one line and 128 + the signal, anything else is reported
    as an internal error (exit code 70)."""

    @functools.wraps(command)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        on_interrupt("")
        try:
            with signals_as_interrupts(), scenario_warnings():
                result = command(*args, **kwargs)
                if (signum := received()) is not None:  # Python swallowed it in a callback
                    raise Interrupted(signum)
                return result
        except PhalanxError as exc:
            raise fail(one_line(exc), exc.exit_code) from None
        except (typer.Exit, typer.Abort, click.exceptions.Exit, click.ClickException, click.Abort):
            raise  # typer's and click's own ways to end a command (Exit is a RuntimeError)
        except KeyboardInterrupt as exc:
            raise interrupted(exc) from None
        except BrokenPipeError:
            raise broken_pipe() from None
        except OSError as exc:
            if exc.errno in (errno.ENOSPC, errno.EDQUOT):  # a write phalanx did not wrap
                where = f" writing {exc.filename}" if exc.filename else ""
                raise fail(f"no space left on the device{where}", EXIT_NUMERICAL_FAILURE) from None
            raise typer.Exit(internal_error(exc)) from None
        except Exception as exc:
            raise typer.Exit(internal_error(exc)) from None

    return wrapper


def interrupted(exc: KeyboardInterrupt) -> typer.Exit:
    """The line of a command stopped by Ctrl-C, SIGTERM or SIGHUP, and its exit code."""
    signum = getattr(exc, "signum", None) or received() or signal.SIGINT
    name = signal.Signals(signum).name
    how = "Ctrl-C (SIGINT)" if signum == signal.SIGINT else name
    kept = getattr(exc, "note", "") or _kept.text or "nothing was written"
    return fail(f"interrupted by {how}; {kept}", 128 + signum)


def broken_pipe() -> typer.Exit:
    """Whoever read stdout went away (`phalanx metrics r.nc | head`): end quietly, and keep
    Python from complaining when it flushes stdout at exit."""
    with contextlib.suppress(OSError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    return typer.Exit(EXIT_BROKEN_PIPE)


def log_dir() -> Path:
    """Where internal-error logs go: $XDG_STATE_HOME/phalanx (default ~/.local/state)."""
    state = os.environ.get("XDG_STATE_HOME") or os.path.join(
        os.path.expanduser("~"), ".local", "state"
    )
    return Path(state) / "phalanx"


def internal_error(exc: BaseException) -> int:
    """Report an exception that escaped a command (a defect) on one line, its traceback in a
    log file; returns the exit code (70)."""
    from .. import __version__

    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%SZ")
    text = "".join(
        [
            f"phalanx {__version__}, Python {sys.version.split()[0]}, {stamp}\n",
            f"command: {' '.join(sys.argv)}\n\n",
            *traceback.format_exception(exc),
        ]
    )
    log = None
    for folder in (log_dir(), Path(tempfile.gettempdir())):
        try:
            folder.mkdir(parents=True, exist_ok=True)
            candidate = folder / f"internal-error-{stamp}-{os.getpid()}.log"
            candidate.write_text(text)
        except OSError:
            continue
        log = candidate
        break
    message = " ".join(str(exc).split())
    message = message if len(message) <= 300 else message[:297] + "..."
    where = f"full traceback in {log}" if log else "the traceback could not be saved"
    fail(f"internal error (a bug in phalanx): {type(exc).__name__}: {message}; {where}")
    return EXIT_INTERNAL_ERROR


def writable_dir(path: Path) -> Path:
    """`path`, created if missing; a one-line error if it cannot be written."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".phalanx-write-test"):
            pass
    except OSError as exc:
        raise fail(f"output folder {str(path)!r} is not writable: {exc.strerror or exc}") from None
    return path
