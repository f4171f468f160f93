"""The `phalanx` command line (a thin layer over the public API in `phalanx/__init__.py`)."""

from ._commands import app, main

__all__ = ["app", "main"]
