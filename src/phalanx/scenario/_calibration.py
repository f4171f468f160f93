"""The calibration file a [detector] table names (`calibration = "cal.toml"`), written by
`phalanx calibrate`: the threshold that gives the stated false-alarm rate for one detector kind
with its options, measured on a scenario's attack-free runs (docs/detection.md).

    [calibration]
    detector = "cusum"                 # the kind, and the options below, it holds for
    false_alarms_per_hour = 1.0
    threshold = 41.7
    ...
    [calibration.options]              # the detector's own keys
    drift = 4.0
    [calibration.residual]             # the residual's keys
    process_noise = 0.01 ...

A relative path is read from the scenario file's folder (the working folder for a bundled
scenario or a mapping). A scenario whose detector or residual keys differ from the file's is
refused: the threshold belongs to those values.
"""

from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path
from typing import Any

from .. import _registry
from .._errors import Problem, ScenarioError

RESIDUAL_KEYS = _registry.DETECTOR_RESIDUAL_KEYS
THRESHOLD_KEYS = _registry.DETECTOR_THRESHOLD_KEYS


def calibration_path(table, source: str) -> Path:
    """Where the table's calibration file is: absolute, or beside the scenario file."""
    path = Path(os.path.expanduser(table.calibration))
    if not path.is_absolute():
        here = Path(source)
        base = here.parent if here.suffix == ".toml" and here.is_file() else Path.cwd()
        path = base / path
    return path


def detector_options(table) -> dict[str, Any]:
    """The detector kind's own keys of a [detector] table (not the residual's or threshold)."""
    return table.model_dump(exclude={"kind", *RESIDUAL_KEYS, *THRESHOLD_KEYS})


def residual_options(table) -> dict[str, Any]:
    return {k: getattr(table, k) for k in RESIDUAL_KEYS}


def read_calibration(path: Path, source: str = "<scenario>") -> dict[str, Any]:
    """The [calibration] table of a calibration file (a ScenarioError naming the file and key
    where it is missing or broken)."""
    where = f"detector.calibration ({path})"
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(source, [Problem(where, "no such file")]) from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ScenarioError(source, [Problem(where, f"unreadable: {exc}")]) from None
    table = data.get("calibration")
    if not isinstance(table, dict):
        raise ScenarioError(source, [Problem(where, "has no [calibration] table")])
    threshold = table.get("threshold")
    if not isinstance(threshold, int | float) or not math.isfinite(threshold) or threshold <= 0:
        why = f"calibration.threshold must be a positive number, got {threshold!r}"
        raise ScenarioError(source, [Problem(where, why)])
    for key in ("detector", "options", "residual"):
        if key not in table:
            raise ScenarioError(source, [Problem(where, f"calibration.{key} is missing")])
    return table


def calibrated_threshold(table, source: str) -> float:
    """The threshold of a [detector] table: its own, or its calibration file's (whose kind and
    options must be the table's)."""
    if table.threshold is not None:
        return float(table.threshold)
    path = calibration_path(table, source)
    cal = read_calibration(path, source)
    where = f"detector.calibration ({path})"
    if cal["detector"] != table.kind:
        raise ScenarioError(source, [Problem(
            where, f"calibrates detector {cal['detector']!r}, but detector.kind is {table.kind!r}"
        )])  # fmt: skip
    for group, ours in (
        ("options", detector_options(table)),
        ("residual", residual_options(table)),
    ):
        theirs = cal[group]
        for key, value in ours.items():
            if key not in theirs or not _same(theirs[key], value):
                was = f"{key} = {theirs[key]!r}" if key in theirs else f"no {key}"
                raise ScenarioError(source, [Problem(
                    f"detector.{key}", f"is {value!r}, but {path} was calibrated with "
                    f"{was}: recalibrate, or use that value"
                )])  # fmt: skip
    return float(cal["threshold"])


def _same(a, b) -> bool:
    if isinstance(a, int | float) and isinstance(b, int | float):
        return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=0.0)
    return a == b
