"""Sweep files (TOML): a base scenario, grid axes, random draws, what to keep. docs/sweeps.md.

A run IS a scenario: the resolved base scenario plus a list of `--set` overrides (the sweep's
fixed `set`, the run's grid values, its random draws). The draws of run i depend only on
(seed, i) — numpy Generator(PCG64(SeedSequence([seed, i]))) — or, with `paired = true`, on
(seed, sample index), so that every grid cell sees the same draws (common random numbers).

Every problem of a sweep file is collected and raised at once as a SweepFileError (one
`file: key.path: problem` line each), as scenario files report theirs.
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
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import pydantic
import tomli_w
from pydantic import Field, model_validator

from .._errors import Problem, Problems, ScenarioError, SweepError
from ..scenario._load import (
    UnreadableToml,
    apply_overrides,
    bundled_names,
    parse_override,
    parse_toml,
    resolve_source,
    scenario_to_toml,
    split_path,
    toml_names,
    validate_scenario,
)
from ..scenario._problems import did_you_mean
from ..scenario._schema import Scenario
from ..scenario._types import Angle, Finite, Positive, Strict


class SweepFileError(Problems, SweepError):
    """A sweep file that cannot be used (the file, its base scenario or a `--set` override):
    `problems` lists every issue found, `source` names the sweep file. The sweep counterpart
    of ScenarioError, with the same `render()`."""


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
    # None: each run's own window, as `phalanx run` takes it (analysis._metrics.default_window)
    metrics_t_start: Annotated[Finite, Field(ge=0)] | None = None
    traces: Traces | None = None
    full_series: list[Annotated[int, Field(ge=0)]] = []  # noqa: RUF012 (run indices that keep result.nc)
    full_series_failed: bool = False  # also keep result.nc of every failed run
    chunk_size: Annotated[int, Field(ge=1)] = 8  # runs per dask task and per store chunk
    batch_width: Annotated[int, Field(ge=1)] = 1  # vmap lanes (results depend on it: fixed)
    # vmap lanes of the sampled-data engine (sim.control_rate; results depend on it: fixed).
    # 1: each run alone, bit for bit `simulate` (a wider batch gained 1.3x, within the noise
    # of its measurement: docs/sweeps.md)
    sampled_batch_width: Annotated[int, Field(ge=1)] = 1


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
    base_toml: str  # the resolved base scenario (after `set` and any `--set`)
    base_scenario: Scenario
    grid_keys: tuple[str, ...]
    cells: tuple[tuple, ...]  # grid values of each cell (full factorial, last key fastest)
    random_keys: tuple[RandomKey, ...]
    grid_dims: tuple[str, ...] = ()  # the store's dimension name of each grid axis
    extra_set: tuple[str, ...] = ()  # `--set` overrides given on top of the file's `set`

    @property
    def n_runs(self) -> int:
        return len(self.cells) * self.spec.samples

    @property
    def sampled_width(self) -> int:
        """The vmap lanes of a batch of sampled-data runs (the file's `sampled_batch_width`):
        fixed by the plan, so every batch of the sweep (and a replay) runs one program."""
        return self.spec.sampled_batch_width

    @property
    def grid_shape(self) -> tuple[int, ...]:
        return tuple(len(self.spec.grid[k]) for k in self.grid_keys)

    @property
    def inputs(self) -> tuple[str, ...]:
        """The expanded random keys, in draw order (the store's `input` coordinate)."""
        return tuple(rk.key for rk in self.random_keys)

    # A chunk is a block of one cell's samples, so that it is one rectangular region of the
    # store (grid index, sample slice) and one Zarr chunk of every per-run array.
    @property
    def chunks_per_cell(self) -> int:
        return math.ceil(self.spec.samples / self.spec.chunk_size)

    @property
    def n_chunks(self) -> int:
        return len(self.cells) * self.chunks_per_cell

    def chunk_runs(self, chunk: int) -> range:
        samples, cs = self.spec.samples, self.spec.chunk_size
        cell, block = divmod(chunk, self.chunks_per_cell)
        first = cell * samples
        return range(first + block * cs, first + min((block + 1) * cs, samples))

    def chunk_of(self, run: int) -> int:
        cell, sample = divmod(run, self.spec.samples)
        return cell * self.chunks_per_cell + sample // self.spec.chunk_size

    def cell_of(self, run: int) -> int:
        return run // self.spec.samples

    def cell_label(self, cell: int) -> str:
        """`key=value, ...` of the cell; a table that only names a kind is shown as that kind."""
        if not self.grid_keys:
            return "all"
        return ", ".join(
            f"{k}={_label_value(v)}" for k, v in zip(self.grid_keys, self.cells[cell], strict=True)
        )

    def grid_coordinate(self, axis: int) -> np.ndarray:
        """The values of grid axis `axis` as a coordinate: numbers (or booleans) as they are,
        anything else as its label (a table naming a kind: that kind)."""
        return grid_coordinate(self.spec.grid[self.grid_keys[axis]])

    def draws(self, run: int) -> list[float]:
        """The random draws of run `run`, in the order of `inputs`."""
        self._check_run(run)
        stream = run % self.spec.samples if self.spec.paired else run
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([self.spec.seed, stream])))
        return [rk.dist.draw(rng, rk.base) for rk in self.random_keys]

    def overrides(self, run: int) -> list[str]:
        """The `--set` overrides (on the resolved base) that make run `run`."""
        self._check_run(run)
        cell = self.cell_of(run)
        out = [
            f"{k}={_toml_value(v)}" for k, v in zip(self.grid_keys, self.cells[cell], strict=True)
        ]
        out += [f"{rk.key}={x!r}" for rk, x in zip(self.random_keys, self.draws(run), strict=True)]
        return out

    def cell_t_finals(self) -> list[float]:
        """sim.t_final of each cell (the base's, or what a grid axis sets)."""
        sim = tomllib.loads(self.base_toml)["sim"]
        out = []
        for cell in self.cells:
            pairs = [
                (k, v)
                for k, v in zip(self.grid_keys, cell, strict=True)
                if k == "sim" or k.startswith("sim.")
            ]
            data = apply_overrides({"sim": copy.deepcopy(sim)}, pairs)
            out.append(float(data["sim"]["t_final"]))
        return out

    def fingerprint(self) -> str:
        """Hash of the sweep file and the resolved base scenario (a resume must match it)."""
        return hashlib.sha256((self.text + "\0" + self.base_toml).encode()).hexdigest()

    def _check_run(self, run: int) -> None:
        if not 0 <= run < self.n_runs:
            raise IndexError(f"run {run} is not in this sweep (0..{self.n_runs - 1})")


def grid_coordinate(values: Sequence) -> np.ndarray:
    """Grid values as one coordinate array: bool, int64 or float64 where every value is one,
    else the labels as strings."""
    if all(isinstance(v, bool) for v in values):
        return np.array(values, dtype=bool)
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return np.array(values, dtype=np.int64)
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return np.array(values, dtype=np.float64)
    return np.array([v if isinstance(v, str) else _label_value(v) for v in values], dtype=object)


# Names of the store's own variables and dimensions, which a grid axis may not take.
STORE_NAMES = frozenset(
    {"run", "sample", "cell", "follower", "trace_time", "input", "override", "status",
     "error", "overrides", "num_steps", "draw"}
)  # fmt: skip


def grid_dim_names(keys: Sequence[str], reserved: frozenset[str] = STORE_NAMES) -> tuple[str, ...]:
    """A short dimension name per grid key: its last part (`controller.k1` -> `k1`), lengthened
    from the end while two keys would share it (`robots[1].params.d1` -> `robots1_params_d1`)
    or it is one of the store's own names."""
    tokens = [_tokens(k) for k in keys]
    depth = [1] * len(keys)
    while True:
        names = ["_".join(t[-d:]) for t, d in zip(tokens, depth, strict=True)]
        clash = [i for i, n in enumerate(names) if names.count(n) > 1 or _taken(n, reserved)]
        grow = [i for i in clash if depth[i] < len(tokens[i])]
        if not grow:
            break
        for i in grow:
            depth[i] += 1
    return tuple(
        f"grid{i}_{n}" if names.count(n) > 1 or _taken(n, reserved) else n
        for i, n in enumerate(names)
    )


def _tokens(key: str) -> list[str]:
    """`robots[4].params.d1` -> ["robots4", "params", "d1"] (indices joined to their list)."""
    out: list[str] = []
    for part in split_path(key):
        if isinstance(part, int) and out:
            out[-1] += str(part) if out[-1][-1].isalpha() else f"_{part}"
        else:
            out.append(str(part))
    return out


def _taken(name: str, reserved: frozenset[str]) -> bool:
    from ..analysis._metrics import RUN_METRICS

    return name in reserved or name in RUN_METRICS or name.startswith("trace_")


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
    lst = _lookup(base, split_path(head))
    if not isinstance(lst, list):
        raise ValueError(f"{head!r} is not a list in the base scenario")
    idx = [k for k in range(len(lst)) if not (head == "robots" and k == root_index)]
    out = []
    for k in idx:
        out += _expand(f"{head}[{k}]{tail}", base, root_index)
    return out


def _base_value(key: str, dump: dict) -> float | None:
    parts = split_path(key)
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


# ----------------------------------------------------------------- reading and checking
# A sweep file names its base scenario; a scenario file has robots, a leader and a formation.
SWEEP_KEYS = frozenset(
    {"base", "grid", "random", "samples", "paired", "chunk_size", "batch_width",
     "sampled_batch_width", "traces", "full_series", "full_series_failed", "metrics",
     "metrics_t_start"}
)  # fmt: skip
SCENARIO_KEYS = frozenset({"robots", "leader", "formation"})


def is_sweep_text(text: str) -> bool:
    """Whether TOML `text` is a sweep file: it has a sweep's own keys (base, grid, random, ...)
    and none of a scenario's required tables. Invalid TOML is not a sweep file."""
    try:
        data = parse_toml(text)
    except (tomllib.TOMLDecodeError, UnreadableToml):
        return False
    return bool(SWEEP_KEYS & data.keys()) and not SCENARIO_KEYS & data.keys()


def is_sweep_file(name: str | os.PathLike) -> bool:
    """Whether `name` is a readable file holding a sweep (a bundled scenario name is not)."""
    path = Path(name)
    try:
        return path.is_file() and is_sweep_text(path.read_text())
    except (OSError, UnicodeDecodeError):
        return False


def is_sweep(name: str | os.PathLike) -> bool:
    """Whether `name` is a sweep file or, when no such file exists, a bundled sweep's name."""
    if Path(name).exists():
        return is_sweep_file(name)
    return os.fspath(name) in bundled_sweep_names()


# ----------------------------------------------------------------- bundled sweeps
def bundled_sweep_dir():
    """The folder of the sweeps that ship with phalanx (inside the package)."""
    return resources.files("phalanx.sweep") / "bundled"


def bundled_sweep_names() -> list[str]:
    return toml_names(bundled_sweep_dir())


def bundled_sweeps() -> dict[str, str]:
    """The sweeps that ship with phalanx: {name: one-line description}; any name loads with
    `load_sweep(name)` and runs with `phalanx sweep NAME`."""
    return {
        name: str(tomllib.loads(bundled_sweep_text(name)).get("description", ""))
        for name in bundled_sweep_names()
    }


def bundled_sweep_text(name: str) -> str:
    return (bundled_sweep_dir() / f"{name}.toml").read_text()


def sweep_source(name_or_path: str | os.PathLike) -> tuple[str, str, Path]:
    """(display name, TOML text, folder a relative `base` starts from) of a sweep file path or
    a bundled sweep's name; a file of that name wins. Raises SweepFileError."""
    text_name = os.fspath(name_or_path)
    path = Path(name_or_path)
    if path.is_file():
        try:
            return str(path), path.read_text(), path.parent
        except (OSError, UnicodeDecodeError) as exc:
            raise SweepFileError(
                str(path), [Problem("", f"cannot read sweep file: {exc}")]
            ) from None
    if path.exists():
        raise SweepFileError(str(path), [Problem("", "is not a regular file")])
    bundled = bundled_sweep_names()
    if text_name in bundled:
        # a bundled sweep's relative `base` is inside the package, next to it
        return text_name, bundled_sweep_text(text_name), Path(str(bundled_sweep_dir()))
    raise SweepFileError(text_name, [Problem("", unknown_sweep_message(text_name, bundled))])


def unknown_sweep_message(name: str, bundled: Sequence[str]) -> str:
    """Why `name` is no sweep, with the closest bundled name (an old `sweeps/NAME.toml` path
    included) and the list of them."""
    if name in bundled_names():
        why = "is a bundled scenario, not a sweep (`phalanx run` runs it)"
    else:
        hint = did_you_mean(name, bundled) or did_you_mean(Path(name).stem, bundled)
        why = f"no such sweep file, and not a bundled sweep{hint}"
    return f"{why} (bundled sweeps: {', '.join(bundled)}; `phalanx sweeps` lists them)"


def load_sweep(source: str | os.PathLike, set: Sequence[str] | None = None) -> SweepPlan:
    """Read, validate and expand a sweep file or a bundled sweep (by name, see
    `bundled_sweeps`; docs/sweeps.md); `set` overrides its base scenario after the file's own
    `set` (`--set` syntax). Raises SweepFileError (a SweepError) listing every problem."""
    name, text, folder = sweep_source(source)
    return plan_from_text(text, name, folder, set=set)


def validate_sweep_file(path: str | os.PathLike, set: Sequence[str] | None = None) -> SweepPlan:
    """Everything `phalanx sweep` checks before it runs, without running or writing anything:
    the file (or bundled sweep), its base scenario with `set`, every grid value, each cell's
    first run, and what it keeps (metrics, trace variables). Raises SweepFileError listing
    every problem."""
    plan = load_sweep(path, set=set)
    outputs_of(plan)
    return plan


def plan_from_text(
    text: str, source: str, folder: Path, set: Sequence[str] | None = None
) -> SweepPlan:
    """The plan of a sweep file's text; `folder` is where a relative `base` path starts."""
    data = _toml(text, source)
    extra = tuple(set or ())
    try:
        spec = SweepSpec.model_validate(data)
    except pydantic.ValidationError as exc:
        problems = _spec_problems(exc)
        base = data.get("base")
        fixed = data.get("set", [])
        if (
            isinstance(base, str)
            and isinstance(fixed, list)
            and all(isinstance(s, str) for s in fixed)
        ):
            problems += _base_of(base, folder, fixed, extra)[1]  # its problems, listed too
        raise SweepFileError(source, problems) from None
    return plan_sweep(spec, None, "", source, text, folder=folder, extra_set=extra)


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
    spec: SweepSpec,
    base_data: dict | None,
    base_source: str,
    source: str,
    text: str,
    *,
    folder: Path = Path("."),
    extra_set: Sequence[str] = (),
) -> SweepPlan:
    """Expand `spec` on the base scenario's file data (unresolved: `set` applies before any
    draw; None: read `spec.base`, relative to `folder`); every grid value and the first run of
    each cell are validated here. Raises SweepFileError listing every problem."""
    extra = tuple(extra_set)
    if base_data is None:
        base_scn, problems = _base_of(spec.base, folder, spec.set, extra)
    else:
        base_scn, problems = _with_set(base_data, base_source, spec.set, extra)
    if base_scn is None:
        raise SweepFileError(source, problems)
    base_toml = scenario_to_toml(base_scn)
    grid_keys = tuple(spec.grid)
    key_problems = _grid_key_problems(grid_keys)
    problems += key_problems
    random_keys, random_problems = _random_keys(spec, tomllib.loads(base_toml))
    problems += random_problems
    plan = SweepPlan(
        spec=spec, text=text, source=source, base_toml=base_toml, base_scenario=base_scn,
        grid_keys=grid_keys, cells=tuple(itertools.product(*(spec.grid[k] for k in grid_keys))),
        random_keys=tuple(random_keys),
        grid_dims=grid_keys if key_problems else grid_dim_names(grid_keys), extra_set=extra,
    )  # fmt: skip
    if not problems:
        problems += _probe_problems(plan)
    problems += _output_problems(plan)
    if problems:
        raise SweepFileError(source, problems)
    return plan


def _toml(text: str, source: str) -> dict:
    try:
        return parse_toml(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepFileError(source, [Problem("", f"is not valid TOML: {exc}")]) from None
    except UnreadableToml as exc:
        raise SweepFileError(source, [Problem("", str(exc))]) from None


def _spec_problems(exc: pydantic.ValidationError) -> list[Problem]:
    problems = []
    for err in exc.errors(include_url=False):
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = f"unknown key {err['loc'][-1]!r}"
        problems.append(Problem(_format_loc(err["loc"]), msg))
    return problems


def _base_of(
    ref: str, folder: Path, fixed: Sequence[str], extra: Sequence[str]
) -> tuple[Scenario | None, list[Problem]]:
    """The base scenario named by `ref` (a bundled name, or a path relative to the sweep
    file's folder) with the overrides, or None and its problems."""
    if not Path(ref).is_absolute() and (folder / ref).is_file():
        ref = str(folder / ref)
    try:
        base_source, base_text = resolve_source(ref)
        base_data = parse_toml(base_text)
    except ScenarioError as exc:
        return None, _scenario_problems(exc, "base")
    except tomllib.TOMLDecodeError as exc:
        return None, [Problem("base", f"{ref} is not valid TOML: {exc}")]
    except UnreadableToml as exc:
        return None, [Problem("base", f"{ref} {exc}")]
    return _with_set(base_data, base_source, fixed, extra)


def _with_set(
    data: dict, base_source: str, fixed: Sequence[str], extra: Sequence[str]
) -> tuple[Scenario | None, list[Problem]]:
    """The base scenario with the file's `set` and the `--set` overrides, or None and every
    problem: each override that does not parse, else what the scenario says."""
    pairs, problems = [], []
    for where, texts in (("set", fixed), ("--set", extra)):
        for t in texts:
            try:
                pairs.append(parse_override(t))
            except ValueError as exc:
                problems.append(Problem(where, str(exc)))
    if problems:
        return None, problems
    try:
        return validate_scenario(apply_overrides(copy.deepcopy(data), pairs), base_source), []
    except ScenarioError as exc:
        return None, _scenario_problems(exc, f"base {exc.source}")
    except ValueError as exc:
        return None, [Problem("set", str(exc))]


def _scenario_problems(exc: ScenarioError, where: str) -> list[Problem]:
    return [Problem(f"{where}: {p.path}" if p.path else where, p.message) for p in exc.problems]


def _grid_key_problems(grid_keys: tuple[str, ...]) -> list[Problem]:
    problems = []
    for key in grid_keys:
        try:
            split_path(key)
        except ValueError as exc:
            problems.append(Problem(f"grid.{key}", str(exc)))
    return problems


def _random_keys(spec: SweepSpec, dump: dict) -> tuple[list[RandomKey], list[Problem]]:
    """Every random key expanded (`robots[*]` to each follower) with its base value, and the
    problems: a relative draw of a key without a number, a draw that a grid axis sets."""
    root_index = [r["id"] for r in dump["robots"]].index(dump["leader"]["robot"])
    keys_out: list[RandomKey] = []
    problems: list[Problem] = []
    for key, dist in spec.random.items():
        try:
            keys = _expand(key, dump, root_index)
        except ValueError as exc:
            problems.append(Problem(f"random.{key}", str(exc)))
            continue
        for k in keys:
            base = _base_value(k, dump)
            if isinstance(dist, Relative) and base is None:
                problems.append(
                    Problem(
                        f"random.{key}",
                        f"{k} has no numeric value in the base scenario (needed by dist = "
                        "'relative')",
                    )
                )
            clash = [g for g in spec.grid if _overlaps(g, spec.grid[g], k)]
            if clash:  # the draw is applied after the grid value and would replace it
                problems.append(
                    Problem(
                        f"random.{key}",
                        f"{k} overlaps the grid axis {clash[0]}; a random draw would silently "
                        "replace the grid values (list the other keys explicitly)",
                    )
                )
            keys_out.append(RandomKey(k, dist, base))
    return keys_out, problems


def _probe_problems(plan: SweepPlan) -> list[Problem]:
    """Every grid value and the first run of each cell must make a valid scenario."""
    problems = []
    probe_runs = sorted({c * plan.spec.samples for c in range(len(plan.cells))})
    t_start = plan.spec.metrics_t_start
    for run in probe_runs[:64]:
        where = f"run {run} ({plan.cell_label(plan.cell_of(run))})"
        try:
            t_final = run_scenario(plan, run).sim.t_final
            if t_start is not None and t_start >= t_final:
                problems.append(Problem("metrics_t_start", _late_window(t_start, t_final, where)))
                t_start = None  # said once
        except ScenarioError as exc:
            problems += [
                Problem(where, f"{p.path}: {p.message}" if p.path else p.message)
                for p in exc.problems
            ]
        except ValueError as exc:
            problems.append(Problem(where, str(exc)))
    return problems


def _late_window(t_start: float, t_final: float, where: str) -> str:
    return (
        f"{t_start:g} s is at or past the end of {where}, at {t_final:g} s (sim.t_final): its "
        "errors' RMS and max would have no sample; leave metrics_t_start out for each run's own "
        "window (t >= 10 s in a run of at least 20 s, otherwise its second half)"
    )


def _output_problems(plan: SweepPlan) -> list[Problem]:
    """What the sweep keeps: full series of runs that exist, metrics that exist, traces of
    per-robot variables on the sample grid, over a horizon that no draw changes."""
    from ..analysis._metrics import RUN_METRICS

    spec, problems = plan.spec, []
    for k in spec.full_series:
        if k >= plan.n_runs:
            problems.append(
                Problem("full_series", f"run {k} is not in the sweep (0..{plan.n_runs - 1})")
            )
    unknown = [m for m in spec.metrics or () if m not in RUN_METRICS]
    if unknown:
        problems.append(
            Problem(
                "metrics",
                f"unknown metric(s) {', '.join(unknown)}; available: {', '.join(RUN_METRICS)}",
            )
        )
    if spec.traces is not None:
        problems += _trace_problems(plan, spec.traces)
    return problems


def _trace_problems(plan: SweepPlan, traces: Traces) -> list[Problem]:
    from ..io._variables import VARIABLES

    problems = []
    rate = plan.base_scenario.sim.sample_rate
    ratio = rate / traces.rate
    if abs(ratio - round(ratio)) > 1e-9:
        problems.append(
            Problem("traces.rate", f"{traces.rate} Hz does not divide sim.sample_rate = {rate} Hz")
        )
    per_robot = {v.name for v in VARIABLES if v.dims == ("robot",)}
    bad = [v for v in traces.vars if v not in per_robot]
    if bad:
        problems.append(
            Problem(
                "traces.vars",
                f"unknown or not per-robot variable(s) {', '.join(bad)}; traces keep one value "
                f"per follower: {', '.join(sorted(per_robot))} (docs/results.md)",
            )
        )
    if "sim.t_final" in plan.inputs:
        problems.append(
            Problem(
                "random.sim.t_final",
                "cannot be drawn while traces are kept (their time axis is fixed)",
            )
        )
    return problems


def outputs_of(plan: SweepPlan) -> tuple[tuple[int, ...], tuple[str, ...]]:
    """Follower ids and the metrics a sweep keeps; the trace variables are checked against a
    2-sample dummy result of the base (a plant or controller of one's own may lack some)."""
    import jax
    import jax.numpy as jnp

    from ..analysis._metrics import FORMATION_COLUMNS
    from ..io._results import to_dataset
    from ..scenario._build import build
    from ..sim._simulate import Trajectory

    built = build(plan.base_scenario)
    wanted = tuple(plan.spec.metrics) if plan.spec.metrics is not None else FORMATION_COLUMNS
    if plan.spec.traces is not None:
        shapes = jax.eval_shape(built.loop.record, jnp.asarray(0.0), built.y0)
        record = jax.tree.map(lambda s: np.zeros((2, *s.shape), s.dtype), shapes)
        traj = Trajectory(np.array([0.0, built.t_final]), record, None, 0, 0)
        ds_vars = set(to_dataset(built, traj).data_vars)
        missing = [v for v in plan.spec.traces.vars if v not in ds_vars]
        if missing:
            raise SweepFileError(
                plan.source,
                [Problem("traces.vars", f"not in this scenario's result: {', '.join(missing)}")],
            )
    return built.follower_ids, wanted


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
