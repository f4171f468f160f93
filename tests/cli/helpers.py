"""What the CLI tests share: an in-process runner and the checks of an error line."""

from __future__ import annotations

import numpy as np

from phalanx.cli._commands import app

FIGURES = (
    "fig3_trajectories.png",
    "fig4_formation_errors.png",
    "fig5_torques.png",
    "fig6_attack_estimates.png",
    "fig7_rbf_outputs.png",
)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SHORT = ["--set", "sim.t_final=0.5"]
# A 12 s run: the metrics cover its second half (the paper's t >= 10 s needs 20 s).
LONG = ["--set", "sim.t_final=12", "--set", "sim.sample_rate=12.5"]
TABLE_HEADERS = ("robot", "leader", "RMS |e1|", "max |e1|", "RMS |e2|", "max |e2|", "peak |tau|")
# each under its name: rich would read "[m]" as a markup tag and drop it if it were not escaped
TABLE_UNITS = ("[m]", "[rad]", "[N m]")


def invoke(runner, *args: str):
    return runner.invoke(app, list(args), env={"COLUMNS": "120"})


def assert_bad_input(result, *fragments: str):
    """Exit 2, one clear line on stderr naming the problem, no traceback."""
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ")
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    assert "Traceback" not in result.output


def arrays_equal_bitwise(a, b) -> None:
    assert set(a.variables) == set(b.variables)
    for name in a.variables:
        x, y = a[name].values, b[name].values
        assert x.dtype == y.dtype, name
        assert x.shape == y.shape, name
        if x.dtype.kind == "f":
            np.testing.assert_array_equal(x.view(np.uint64), y.view(np.uint64), err_msg=name)
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)
