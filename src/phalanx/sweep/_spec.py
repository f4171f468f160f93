"""Sweep files (TOML): a base scenario, grid axes, random draws, what to keep. docs/sweeps.md.

A run IS a scenario: the resolved base scenario plus a list of `--set` overrides (the sweep's
fixed `set`, the run's grid values, its random draws). The draws of run i depend only on
(seed, i) — numpy Generator(PCG64(SeedSequence([seed, i]))) — or, with `paired = true`, on
(seed, sample index), so that every grid cell sees the same draws (common random numbers).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import pydantic
import tomli_w
from pydantic import Field, model_validator

from .._errors import Problem, ScenarioError, SweepError
from ..scenario._load import (
    _split_path,
    apply_overrides,
    parse_override,
    resolve_source,
    scenario_to_toml,
    validate_scenario,
)
from ..scenario._schema import Scenario
from ..scenario._types import Angle, Finite, Positive, Strict


# ----------------------------------------------------------------- distributions
class Uniform(Strict):
    dist: Literal["uniform"]
    low: Angle
    high: Angle

    @model_validator(mode="after")
    def _order(self):
        if not self.low < self.high:
            raise ValueError(f"low ({self.low}) must be below high ({self.high})")
        return self

    def draw(self, rng: np.random.Generator, base: float | None) -> float:
        return float(rng.uniform(self.low, self.high))


class Normal(Strict):
    dist: Literal["normal"]
    mean: Finite
    std: Positive

    def draw(self, rng: np.random.Generator, base: float | None) -> float:
        return float(rng.normal(self.mean, self.std))


class Relative(Strict):
    """Uniform in [base (1 - p), base (1 + p)] around the base scenario's value."""

    dist: Literal["relative"]
    p: Annotated[Finite, Field(gt=0, lt=1)]

    def draw(self, rng: np.random.Generator, base: float | None) -> float:
        assert base is not None
        return float(base * rng.uniform(1.0 - self.p, 1.0 + self.p))


Distribution = Annotated[Uniform | Normal | Relative, Field(discriminator="dist")]


class Traces(Strict):
    vars: Annotated[list[str], Field(min_length=1)] = ["e1", "e2"]  # noqa: RUF012
    rate: Positive = 2.0  # [Hz]; must divide the scenario's sample_rate


class SweepSpec(Strict):
    name: str = "sweep"
    description: str = ""
    base: str  # a bundled scenario name or a path (relative to the sweep file)
    set: list[str] = []  # noqa: RUF012 (fixed overrides of the base, `--set` syntax)
    grid: dict[str, Annotated[list[Any], Field(min_length=1)]] = {}  # noqa: RUF012
    random: dict[str, Distribution] = {}  # noqa: RUF012
    samples: Annotated[int, Field(ge=1)] = 1
    seed: Annotated[int, Field(ge=0)] = 0
    paired: bool = False
    metrics: list[str] | None = None  # default: metrics.FORMATION_COLUMNS; any of RUN_METRICS
    metrics_t_start: Annotated[Finite, Field(ge=0)] = 10.0
    traces: Traces | None = None
    full_series: list[Annotated[int, Field(ge=0)]] = []  # noqa: RUF012 (run indices that keep result.nc)
    full_series_failed: bool = False  # also keep result.nc of every failed run
    chunk_size: Annotated[int, Field(ge=1)] = 8  # runs per dask task and per store chunk
    batch_width: Annotated[int, Field(ge=1)] = 1  # vmap lanes (results depend on it: fixed)


# ----------------------------------------------------------------- the plan
@dataclass(frozen=True)
class RandomKey:
    key: str  # expanded (no [*])
    dist: Any
    base: float | None


@dataclass(frozen=True)
class SweepPlan:
    spec: SweepSpec
    text: str  # the sweep file
    source: str
    base_toml: str  # the resolved base scenario (after `set`)
    base_scenario: Scenario
    grid_keys: tuple[str, ...]
    cells: tuple[tuple, ...]  # grid values of each cell (full factorial, last key fastest)
    random_keys: tuple[RandomKey, ...]

    @property
    def n_runs(self) -> int:
        return len(self.cells) * self.spec.samples

    @property
    def n_chunks(self) -> int:
        return math.ceil(self.n_runs / self.spec.chunk_size)

    def chunk_runs(self, chunk: int) -> range:
        cs = self.spec.chunk_size
        return range(chunk * cs, min((chunk + 1) * cs, self.n_runs))

    def cell_of(self, run: int) -> int:
        return run // self.spec.samples

    def cell_label(self, cell: int) -> str:
        """`key=value, ...` of the cell; a table that only names a kind is shown as that kind."""
        if not self.grid_keys:
            return "all"
        return ", ".join(
            f"{k}={_label_value(v)}" for k, v in zip(self.grid_keys, self.cells[cell], strict=True)
        )

    def overrides(self, run: int) -> list[str]:
        """The `--set` overrides (on the resolved base) that make run `run`."""
        if not 0 <= run < self.n_runs:
            raise IndexError(f"run {run} is not in this sweep (0..{self.n_runs - 1})")
        cell, sample = divmod(run, self.spec.samples)
        out = [
            f"{k}={_toml_value(v)}" for k, v in zip(self.grid_keys, self.cells[cell], strict=True)
        ]
        stream = sample if self.spec.paired else run
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([self.spec.seed, stream])))
        for rk in self.random_keys:
            out.append(f"{rk.key}={rk.dist.draw(rng, rk.base)!r}")
        return out

    def fingerprint(self) -> str:
        """Hash of the sweep file and the resolved base scenario (a resume must match it)."""
        return hashlib.sha256((self.text + "\0" + self.base_toml).encode()).hexdigest()


def _label_value(v) -> str:
    if isinstance(v, dict) and set(v) == {"kind"}:
        return str(v["kind"])
    return _toml_value(v)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, int | str):
        return json.dumps(v) if isinstance(v, str) else str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {v!r} as a TOML value")


def _format_loc(loc) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ("uniform", "normal", "relative"):
            continue  # discriminator tags
        else:
            out += f".{part}" if out else str(part)
    return out


def _lookup(data, parts):
    node = data
    for p in parts:
        if isinstance(p, int):
            if not isinstance(node, list) or p >= len(node):
                return None
            node = node[p]
        else:
            if not isinstance(node, dict) or p not in node:
                return None
            node = node[p]
    return node


def _expand(key: str, base: dict, root_index: int) -> list[str]:
    """`a[*].b` -> every index of list a (for `robots[*]`: every robot but the root leader)."""
    if "[*]" not in key:
        return [key]
    head, tail = key.split("[*]", 1)
    lst = _lookup(base, _split_path(head))
    if not isinstance(lst, list):
        raise ValueError(f"{head!r} is not a list in the base scenario")
    idx = [k for k in range(len(lst)) if not (head == "robots" and k == root_index)]
    out = []
    for k in idx:
        out += _expand(f"{head}[{k}]{tail}", base, root_index)
    return out


def _base_value(key: str, dump: dict) -> float | None:
    parts = _split_path(key)
    v = _lookup(dump, parts)
    if (
        v is None
        and len(parts) == 4
        and parts[0] == "robots"
        and parts[2] in ("params", "controller")
    ):
        v = _lookup(dump, ["robot_params" if parts[2] == "params" else "controller", parts[3]])
    return v if isinstance(v, int | float) and not isinstance(v, bool) else None


def _overlaps(grid_key: str, grid_values: list, random_key: str) -> bool:
    """Whether a draw of `random_key` would replace what the grid axis sets: the same key, or a
    key inside a table that some grid value spells out (a table value that leaves the key out,
    such as `controller = [{ kind = "secure" }]` under a draw of controller.k1, is fine)."""
    if random_key == grid_key:
        return True
    if not random_key.startswith(grid_key + "."):
        return random_key.startswith(grid_key + "[")  # an element of a list the grid sets
    rest = random_key[len(grid_key) + 1 :]
    for value in grid_values:
        node = value
        for part in rest.split("."):
            name = part.split("[", 1)[0]
            if not isinstance(node, dict) or name not in node:
                break
            node = node[name]
            if "[" in part:  # an element of a list the grid value sets
                return True
        else:
            return True
    return False


def load_sweep(path: str | os.PathLike) -> SweepPlan:
    """Read, validate and expand a sweep file (docs/sweeps.md); raises SweepError listing every
    problem."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError(f"{path}: cannot read sweep file: {exc}") from None
    return plan_from_text(text, str(path), path.parent)


def plan_from_text(text: str, source: str, folder: Path) -> SweepPlan:
    """The plan of a sweep file's text; `folder` is where a relative `base` path starts."""
    spec = _validated_spec(_toml(text, source), source)
    base_ref = spec.base
    if not Path(base_ref).is_absolute() and (folder / base_ref).is_file():
        base_ref = str(folder / base_ref)
    try:
        base_source, base_text = resolve_source(base_ref)
        base_data = tomllib.loads(base_text)
    except ScenarioError as exc:
        raise SweepError(f"{source}: base: " + exc.render().replace("\n", "\n  ")) from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{source}: base: {base_ref} is not valid TOML: {exc}") from None
    return plan_sweep(spec, base_data, base_source, source, text)


def plan_grid(
    base: Scenario,
    grid: Mapping[str, list],
    set: Sequence[str] = (),
    name: str = "sweep",
) -> SweepPlan:
    """The plan of a grid over an in-memory scenario (no random draws): what `compare` runs,
    a one-axis grid over `controller`."""
    spec = SweepSpec(name=name, base=base._source, set=list(set), grid=dict(grid))
    text = tomli_w.dumps(spec.model_dump(exclude_none=True))  # what the fingerprint covers
    data = base.model_dump(mode="python", by_alias=True, exclude_none=True)
    return plan_sweep(spec, data, base._source, base._source, text)


def plan_sweep(
    spec: SweepSpec, base_data: dict, base_source: str, source: str, text: str
) -> SweepPlan:
    """Expand `spec` on the base scenario's file data (unresolved: `set` applies before any
    draw); every grid value and the first run of each cell are validated here."""
    base_scn = _base_scenario(spec, base_data, base_source, source)
    base_toml = scenario_to_toml(base_scn)
    grid_keys = tuple(spec.grid)
    problems = _grid_key_problems(grid_keys, source)
    random_keys, random_problems = _random_keys(spec, tomllib.loads(base_toml), source)
    problems += random_problems
    plan = SweepPlan(
        spec=spec, text=text, source=source, base_toml=base_toml, base_scenario=base_scn,
        grid_keys=grid_keys, cells=tuple(itertools.product(*(spec.grid[k] for k in grid_keys))),
        random_keys=tuple(random_keys),
    )  # fmt: skip
    if not problems:
        problems += _probe_problems(plan)
    problems += _output_problems(plan)
    if problems:
        raise SweepError("\n".join(problems))
    return plan


def _toml(text: str, source: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{source}: is not valid TOML: {exc}") from None


def _validated_spec(data: dict, source: str) -> SweepSpec:
    try:
        return SweepSpec.model_validate(data)
    except pydantic.ValidationError as exc:
        lines = []
        for err in exc.errors(include_url=False):
            msg = err["msg"].removeprefix("Value error, ")
            if err["type"] == "extra_forbidden":
                msg = f"unknown key {err['loc'][-1]!r}"
            lines.append(f"{source}: {_format_loc(err['loc'])}: {msg}")
        raise SweepError("\n".join(lines)) from None


def _base_scenario(spec: SweepSpec, data: dict, base_source: str, source: str) -> Scenario:
    """The base scenario with the sweep's fixed `set` overrides."""
    try:
        data = apply_overrides(copy.deepcopy(data), [parse_override(s) for s in spec.set])
        return validate_scenario(data, base_source)
    except ScenarioError as exc:
        raise SweepError(f"{source}: base: " + exc.render().replace("\n", "\n  ")) from None
    except (ValueError, tomllib.TOMLDecodeError) as exc:
        raise SweepError(f"{source}: set: {exc}") from None


def _grid_key_problems(grid_keys: tuple[str, ...], source: str) -> list[str]:
    problems = []
    for key in grid_keys:
        try:
            _split_path(key)
        except ValueError as exc:
            problems.append(f"{source}: grid.{key}: {exc}")
    return problems


def _random_keys(spec: SweepSpec, dump: dict, source: str) -> tuple[list[RandomKey], list[str]]:
    """Every random key expanded (`robots[*]` to each follower) with its base value, and the
    problems: a relative draw of a key without a number, a draw that a grid axis sets."""
    root_index = [r["id"] for r in dump["robots"]].index(dump["leader"]["robot"])
    keys_out: list[RandomKey] = []
    problems: list[str] = []
    for key, dist in spec.random.items():
        try:
            keys = _expand(key, dump, root_index)
        except ValueError as exc:
            problems.append(f"{source}: random.{key}: {exc}")
            continue
        for k in keys:
            base = _base_value(k, dump)
            if isinstance(dist, Relative) and base is None:
                problems.append(
                    f"{source}: random.{key}: {k} has no numeric value in the base scenario "
                    "(needed by dist = 'relative')"
                )
            clash = [g for g in spec.grid if _overlaps(g, spec.grid[g], k)]
            if clash:  # the draw is applied after the grid value and would replace it
                problems.append(
                    f"{source}: random.{key}: {k} overlaps the grid axis {clash[0]}; a random "
                    "draw would silently replace the grid values (list the other keys explicitly)"
                )
            keys_out.append(RandomKey(k, dist, base))
    return keys_out, problems


def _probe_problems(plan: SweepPlan) -> list[str]:
    """Every grid value and the first run of each cell must make a valid scenario."""
    problems = []
    probe_runs = sorted({c * plan.spec.samples for c in range(len(plan.cells))})
    for run in probe_runs[:64]:
        try:
            run_scenario(plan, run)
        except ScenarioError as exc:
            problems.append(
                f"{plan.source}: run {run} ({plan.cell_label(plan.cell_of(run))}): "
                + exc.render().replace("\n", "; ")
            )
        except ValueError as exc:
            problems.append(f"{plan.source}: run {run}: {exc}")
    return problems


def _output_problems(plan: SweepPlan) -> list[str]:
    """What the sweep keeps: full series of runs that exist, traces on the sample grid."""
    spec, source, problems = plan.spec, plan.source, []
    for k in spec.full_series:
        if k >= plan.n_runs:
            problems.append(
                f"{source}: full_series: run {k} is not in the sweep (0..{plan.n_runs - 1})"
            )
    if spec.traces is not None:
        rate = plan.base_scenario.sim.sample_rate
        ratio = rate / spec.traces.rate
        if abs(ratio - round(ratio)) > 1e-9:
            problems.append(
                f"{source}: traces.rate: {spec.traces.rate} Hz does not divide "
                f"sim.sample_rate = {rate} Hz"
            )
    return problems


def scenario_from(base_toml: str, overrides: list[str], source: str = "run") -> Scenario:
    """The scenario of a run: the resolved base scenario plus its overrides."""
    data = tomllib.loads(base_toml)
    try:
        data = apply_overrides(data, [parse_override(o) for o in overrides])
    except ValueError as exc:
        raise ScenarioError(source, [Problem("", str(exc))]) from None
    return validate_scenario(data, source)


def run_scenario(plan: SweepPlan, run: int) -> Scenario:
    return scenario_from(plan.base_toml, plan.overrides(run), f"run {run}")
