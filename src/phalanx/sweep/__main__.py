"""`python -m phalanx.sweep sweep|summary|replay ...` (the same commands as `phalanx`)."""

import os

import typer

from .commands import register

app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False)
register(app)

if __name__ == "__main__":
    os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")
    app()
