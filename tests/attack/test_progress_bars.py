"""The attack command's progress bars, drawn on an 80-column terminal (no simulation)."""

from __future__ import annotations

import io
import re
from types import SimpleNamespace

import pytest
from rich.console import Console

import phalanx._progress as progress_module
from phalanx.attack._study import _count_bar
from phalanx.attack._synthesize import Iteration, iteration_bar

ELAPSED = re.compile(r"\d+:\d\d:\d\d")


@pytest.fixture
def screen(monkeypatch) -> io.StringIO:
    """What the bars draw on a terminal 80 columns wide."""
    text = io.StringIO()
    console = Console(file=text, width=80, force_terminal=True, color_system=None)
    monkeypatch.setattr(progress_module, "stderr_console", lambda: console)
    return text


def _last_line(screen: io.StringIO, start: str) -> str:
    lines = re.split(r"[\r\n]", re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", screen.getvalue()))
    return [line for line in lines if line.startswith(start)][-1]


def test_the_random_search_bar_counts_the_draws_the_report_names(screen):
    with _count_bar("secure-hardened: random search", 3, True) as step:
        for _ in range(3):
            step()
    line = _last_line(screen, "secure-hardened: random search")
    assert " 3/3 " in line and ELAPSED.search(line), line  # not 4/4, and the time not cut


def test_the_iteration_bar_keeps_its_count_and_time_on_80_columns(screen):
    problem = SimpleNamespace(objective=SimpleNamespace(unit="m"), base=SimpleNamespace(
        name="paper-sine"))  # fmt: skip
    options = SimpleNamespace(restarts=3, iterations=30)
    with iteration_bar(problem, options, True) as update:
        update(Iteration(restart=0, iteration=0, value=0.123456, best=0.123456, broke_at=None))
    line = _last_line(screen, "attack on paper-sine")
    assert " 1/90 " in line and ELAPSED.search(line), line
    assert "restart 1: 0.12346 m" in line, line
