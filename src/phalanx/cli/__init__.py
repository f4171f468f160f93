"""The `phalanx` command line (a thin layer over the public API in `phalanx/__init__.py`)."""

from __future__ import annotations

import sys

TYPE_CHECKING = False  # typing's constant; typing itself is imported inside main's guard
if TYPE_CHECKING:
    from typing import Any

    from ._commands import app

__all__ = ["app", "main"]

EXIT_INTERRUPTED = 128 + 2  # SIGINT


def main() -> None:
    """The console script. The commands are imported here rather than with this package, so
    that a Ctrl-C while typer, rich and the commands load ends with one line and exit 130, not
    a KeyboardInterrupt traceback; each command then handles its own interrupts."""
    try:
        from ..io._interrupt import extensions_load_whole

        extensions_load_whole()  # before JAX: a Ctrl-C inside its extension's start crashes it
        from ._commands import main as run_app
    except KeyboardInterrupt:
        sys.stderr.write("error: interrupted (Ctrl-C) while starting; nothing was done\n")
        raise SystemExit(EXIT_INTERRUPTED) from None
    run_app()


def __getattr__(name: str) -> Any:
    if name == "app":  # the typer app, for tests and for embedding
        from ._commands import app as typer_app

        return typer_app
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
