"""`python -m phalanx.sweep sweep|sweeps|summary|replay ...` (the same commands as `phalanx`)."""

from .._config import set_process_defaults

set_process_defaults()  # before anything imports equinox or starts XLA

import typer  # noqa: E402

from ..cli._sweep import register  # noqa: E402

app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False)
register(app)

if __name__ == "__main__":
    app()
