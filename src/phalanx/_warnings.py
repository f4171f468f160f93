"""Warnings of phalanx's own, and where they point: at the user's line, not at phalanx's."""

from __future__ import annotations

import sys
from pathlib import Path


class ScenarioWarning(UserWarning):
    """A scenario value that validates but is most likely in another unit: its message names
    the file, the key, the value and the likely intent (scenario/_plausible.py)."""


_PACKAGE = str(Path(__file__).resolve().parent)  # phalanx's own folder


def caller_stacklevel() -> int:
    """The `stacklevel` for a `warnings.warn` in the function that calls this one: the first
    frame outside phalanx (the user's line that called a public function: metrics, compare,
    load_scenario, run_sweep, ...), however deep inside phalanx the warning arose."""
    frame, level = sys._getframe(2), 2  # level 1: the function that warns, inside phalanx
    while frame.f_back is not None and frame.f_code.co_filename.startswith(_PACKAGE):
        frame, level = frame.f_back, level + 1
    return level
