"""The in-process runner of the CLI tests (typer's CliRunner)."""

import pytest
from typer.testing import CliRunner


@pytest.fixture(scope="module")
def runner():
    return CliRunner()
