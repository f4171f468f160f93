"""Reading scenario files: TOML -> overrides (`--set`) -> validated Scenario, with every
problem reported at once as `file: key.path: message`, never as a traceback."""

from __future__ import annotations

import copy
import math
import os
import tomllib
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pydantic
import tomli_w

from .._errors import Problem, ScenarioError
from ..robots._leader import waypoint_profile
from ._plausible import warn_implausible
from ._problems import did_you_mean, problems_from
from ._schema import Distribution, RobotParamsSpec, Scenario


# --------------------------------------------------------------------- bundled scenarios
def bundled_dir():
    return resources.files("phalanx.scenario") / "bundled"


def toml_names(folder) -> list[str]:
    """The names (without .toml) of the TOML files of a package folder, sorted."""
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def bundled_names() -> list[str]:
    return toml_names(bundled_dir())


def bundled_scenarios() -> dict[str, str]:
    """The scenarios that ship with phalanx: {name: one-line description}; any name loads
    with `load_scenario(name)`."""
    return {name: bundled_description(name) for name in bundled_names()}


def bundled_description(name: str) -> str:
    data = tomllib.loads((bundled_dir() / f"{name}.toml").read_text())
    return str(data.get("description", ""))


def resolve_source(name_or_path: str) -> tuple[str, str]:
    """(display name, TOML text) of a file path or a bundled scenario name."""
    path = Path(name_or_path)
    if path.is_file():
        try:
            raw = path.read_bytes()
        except OSError as exc:
            raise ScenarioError(
                str(path), [Problem("", f"cannot read file: {exc.strerror}")]
            ) from None
        if b"\x00" in raw:
            raise ScenarioError(str(path), [Problem("", "is a binary file, not a TOML scenario")])
        try:
            return str(path), raw.decode("utf-8")
        except UnicodeDecodeError:
            raise ScenarioError(str(path), [Problem("", "is not UTF-8 text")]) from None
    if path.exists():
        raise ScenarioError(str(path), [Problem("", "is not a regular file")])
    if name_or_path in bundled_names():
        return name_or_path, (bundled_dir() / f"{name_or_path}.toml").read_text()
    if path.suffix == ".toml" or len(path.parts) > 1:  # meant as a file
        folder = "" if path.parent.is_dir() else f", and there is no folder {path.parent}"
        named = did_you_mean(path.stem, bundled_names())
        also = f"; a bundled scenario is named without .toml{named}" if named else ""
        raise ScenarioError(str(path), [Problem("", f"no such file{folder}{also}")])
    hint = did_you_mean(name_or_path, bundled_names())
    raise ScenarioError(
        name_or_path,
        [
            Problem(
                "",
                "unknown scenario: neither a file nor a bundled scenario"
                f"{hint} (bundled: {', '.join(bundled_names())})",
            )
        ],
    )


# --------------------------------------------------------------------- --set overrides
def split_path(key: str) -> list[str | int]:
    parts: list[str | int] = []
    for token in key.split("."):
        name, *indices = token.split("[")
        if not name.strip():
            raise ValueError(f"malformed key {key!r} (empty name before '.' or '[')")
        if name:
            parts.append(name)
        for idx in indices:
            if not idx.endswith("]") or not idx[:-1].strip().isdigit():
                raise ValueError(f"malformed index in key {key!r}")
            parts.append(int(idx[:-1]))
    if not parts or any(p == "" for p in parts):
        raise ValueError(f"malformed key {key!r}")
    return parts


def parse_override(text: str) -> tuple[str, object]:
    """'a.b[2].c=value' -> ('a.b[2].c', value); the value is read as TOML, else as a string;
    `null` removes the key."""
    if "=" not in text:
        raise ValueError(f"--set expects key=value, got {text!r}")
    key, value = (s.strip() for s in text.split("=", 1))
    split_path(key)
    if value == "null":  # TOML has no null: `--set safety=null` removes the key (its default)
        return key, None
    try:
        parsed = parse_toml(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value
    except UnreadableToml as exc:
        raise ValueError(f"--set {key}: {exc}") from None
    return key, parsed


MAX_DEPTH = 64  # arrays and tables inside each other; the schema's deepest key needs 7


TOO_DEEP = f"arrays or tables are nested more than {MAX_DEPTH} levels deep"


class UnreadableToml(ValueError):
    """TOML that tomllib reads but phalanx refuses, or that makes tomllib fail otherwise than
    with a TOMLDecodeError."""


def parse_toml(text: str) -> dict:
    """tomllib.loads, with nesting beyond MAX_DEPTH refused (tomllib recurses per level and
    would raise RecursionError near Python's limit) and an integer of more digits than Python
    converts (a plain ValueError of tomllib) said as such."""
    try:
        data = tomllib.loads(text)
    except RecursionError:
        raise UnreadableToml(TOO_DEEP) from None
    except tomllib.TOMLDecodeError:
        raise
    except ValueError as exc:  # "Exceeds the limit (4300 digits) for integer string conversion"
        reason = str(exc).split(";")[0]  # not Python's advice on sys.set_int_max_str_digits
        raise UnreadableToml(f"holds a number that cannot be read: {reason}") from None
    if nesting_depth(data) > MAX_DEPTH:
        raise UnreadableToml(TOO_DEEP)
    return data


def nesting_depth(data: object) -> int:
    """How deep lists and dicts are nested in `data` (iterative: no recursion limit)."""
    deepest, stack = 0, [(data, 0)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, dict | list | tuple):
            depth += 1
            deepest = max(deepest, depth)
            if depth <= MAX_DEPTH:  # deeper is refused anyway: stop looking
                stack.extend(
                    (v, depth) for v in (node.values() if isinstance(node, dict) else node)
                )
    return deepest


def text_problems(data: object) -> list[Problem]:
    """Strings the result file cannot hold: an embedded NUL (NetCDF/HDF5 strings end at it) or
    a lone surrogate (no UTF-8 encoding), in any key or value, with the key path."""
    problems, stack = [], [(data, "")]
    while stack:
        node, path = stack.pop()
        if isinstance(node, dict):
            for k, v in node.items():
                key = f"{path}.{k}" if path else str(k)
                bad = _bad_text(k) if isinstance(k, str) else None
                if bad:
                    problems.append(Problem(path, f"the key {k!r} {bad}"))
                else:
                    stack.append((v, key))
        elif isinstance(node, list | tuple):
            stack.extend((v, f"{path}[{i}]") for i, v in enumerate(node))
        elif isinstance(node, str):
            bad = _bad_text(node)
            if bad:
                problems.append(Problem(path, bad))
    return sorted(problems, key=lambda p: p.path)


def _bad_text(text: str) -> str | None:
    if "\x00" in text:
        return "contains a NUL character (\\x00), which a result file cannot hold"
    try:
        text.encode("utf-8")
    except UnicodeEncodeError as exc:
        char = text[exc.start]
        return f"contains {char!r}, a lone surrogate: not Unicode text a result file can hold"
    return None


def apply_overrides(data: dict, overrides: list[tuple[str, object]]) -> dict:
    for key, value in overrides:
        parts = split_path(key)
        node = data
        for k, part in enumerate(parts[:-1]):
            nxt = parts[k + 1]
            if isinstance(part, int):
                if not isinstance(node, list) or part >= len(node):
                    raise ValueError(f"--set {key}: index [{part}] is out of range")
                node = node[part]
            else:
                if not isinstance(node, dict):
                    raise ValueError(f"--set {key}: {part!r} is not inside a table")
                node = node.setdefault(part, [] if isinstance(nxt, int) else {})
        last = parts[-1]
        if last == "kind" and _switches_kind(parts, node, value):
            node.clear()  # another kind starts from its own defaults
        if isinstance(last, int):
            if not isinstance(node, list) or last >= len(node):
                raise ValueError(f"--set {key}: index [{last}] is out of range")
            node[last] = value
        elif isinstance(node, dict):
            if value is None:
                node.pop(last, None)  # null: the key as if never given
            else:
                node[last] = value
        else:
            raise ValueError(f"--set {key}: {last!r} is not inside a table")
    return data


KIND_TABLES = ("controller", "plant")  # tables whose other keys belong to their kind


def _switches_kind(parts: list, node, value) -> bool:
    """`--set controller.kind=X` (or a robot's, or a plant's) to another kind than the table
    has: its other keys are the old kind's options, so the table restarts from X's defaults,
    as a robot's own controller table with another kind does."""
    return (
        len(parts) >= 2
        and parts[-2] in KIND_TABLES
        and isinstance(node, dict)
        and "kind" in node
        and node["kind"] != value
    )


Overrides = Mapping[str, Any] | Sequence[str] | str | None


def load_scenario(source: str | os.PathLike | Mapping[str, Any], set: Overrides = None) -> Scenario:
    """A validated scenario from a TOML file, a bundled scenario's name or a mapping of the
    file's tables, with `set` overrides applied first: a mapping of key paths to values
    (`{"sim.t_final": 20, "formation.edges[0].l_d": 2.5}`) or `--set` strings
    (`["sim.t_final=20"]`, the value read as TOML). Raises ScenarioError listing every
    problem with its file and key path."""
    if isinstance(source, Mapping):
        name = str(source.get("name", "<scenario>"))
        if nesting_depth(source) > MAX_DEPTH:
            raise ScenarioError(name, [Problem("", TOO_DEEP)])
        data = copy.deepcopy(dict(source))
    else:
        name, text = resolve_source(os.fspath(source))
        try:
            data = parse_toml(text)
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(name, [Problem("", f"is not valid TOML: {exc}")]) from None
        except UnreadableToml as exc:
            raise ScenarioError(name, [Problem("", str(exc))]) from None
    if not data:
        raise ScenarioError(name, [Problem("", "is empty")])
    return validate_scenario(with_overrides(data, set, name), name)


def with_overrides(data: dict, overrides: Overrides, source: str) -> dict:
    """`data` with `overrides` applied (see load_scenario); a bad key is a ScenarioError."""
    try:
        if isinstance(overrides, Mapping):
            pairs = [(str(k), v) for k, v in overrides.items()]
            for key, _ in pairs:
                split_path(key)
        else:
            texts = [overrides] if isinstance(overrides, str) else list(overrides or [])
            pairs = [parse_override(o) for o in texts]
        return apply_overrides(data, pairs)
    except ValueError as exc:
        raise ScenarioError(source, [Problem("", str(exc))]) from None


def validate_scenario(data: dict, source: str = "<scenario>", warn: bool = True) -> Scenario:
    """The Scenario of `data` (the file's tables); `source` names it in errors and is kept.
    With `warn`, a value most likely in another unit is a ScenarioWarning (_plausible.py)."""
    if nesting_depth(data) > MAX_DEPTH:
        raise ScenarioError(source, [Problem("", TOO_DEEP)])
    text = text_problems(data)
    if text:
        raise ScenarioError(source, text)
    try:
        scn = Scenario.model_validate(data)
    except pydantic.ValidationError as exc:
        raise ScenarioError(source, problems_from(exc, Scenario)) from None
    scn._source = source
    if warn:
        warn_implausible(scn, source)
    return scn


def scenario_to_toml(scenario: Scenario) -> str:
    """The fully resolved scenario (every default filled in, every random quantity drawn, see
    `resolve`) as TOML: plain numbers that re-run bit for bit."""
    data = resolve(scenario).model_dump(mode="python", exclude_none=True, by_alias=True)
    return tomli_w.dumps(_toml_safe(data))


# --------------------------------------------------------------------- resolution
def resolve(scenario: Scenario) -> Scenario:
    """The same scenario with plain numbers only: robot parameter distributions sampled,
    `random` signals drawn (as the equivalent `multisine`) and a waypoint path turned into the
    leader's (v, omega) signals. A pure function of the scenario: every draw comes from a numpy
    Generator seeded by (sim.seed, what is drawn), so adding a robot or an attack does not change
    the other draws. Idempotent; `build` and `scenario_to_toml` call it."""
    data = scenario.model_dump(mode="python", exclude_none=True, by_alias=True)
    changed = _resolve_params(scenario, data)
    changed |= _resolve_signals(scenario, data)
    changed |= _resolve_path(scenario, data)
    changed |= _resolve_sensor_presets(scenario, data)
    return validate_scenario(data, scenario._source, warn=False) if changed else scenario


def rng_for(seed: int, *labels: int | str) -> np.random.Generator:
    """A Generator for one named random quantity: labels are ints or strings (as UTF-8 bytes)."""
    entropy = [seed] + [
        lab if isinstance(lab, int) else int.from_bytes(lab.encode(), "little") for lab in labels
    ]
    return np.random.default_rng(np.random.SeedSequence(entropy))


def _draw(dist, support, rng: np.random.Generator) -> float:
    """One sample; a normal is truncated to the admissible range by rejection (deterministic:
    the same stream; the mean is admissible, so each draw is accepted with probability >= 1/2)."""
    if dist.dist == "uniform":
        low, high = dist.support
        return float(rng.uniform(low, high))
    for _ in range(1000):
        x = float(rng.normal(dist.mean, dist.std))
        if support.admits(x):
            return x
    raise RuntimeError("unreachable: 1000 rejected draws of a truncated normal")


def _resolve_params(scn: Scenario, data: dict) -> bool:
    """Each follower draws every distribution-valued parameter (its own or the scenario-wide
    one) from (seed, 'param', robot id, name); the drawn numbers become its `params`, and the
    scenario-wide entry becomes the distribution's centre (used by no follower)."""
    changed = False
    for k, robot in enumerate(scn.robots):
        for name in RobotParamsSpec.model_fields:
            own = getattr(robot.params, name)
            value = own if own is not None else getattr(scn.robot_params, name)
            if not isinstance(value, Distribution):
                continue
            if robot.id == scn.leader.robot:  # kinematic: its parameters are not used
                sample = value.centre if own is not None else None
            else:
                rng = rng_for(scn.sim.seed, "param", robot.id, name)
                sample = _draw(value, RobotParamsSpec.support(name), rng)
            if sample is not None:
                data["robots"][k].setdefault("params", {})[name] = sample
            changed = True
    for name in RobotParamsSpec.model_fields:
        value = getattr(scn.robot_params, name)
        if isinstance(value, Distribution):
            data["robot_params"][name] = value.centre
    return changed


def _filled(table: dict, preset: str, under: dict | None = None) -> dict:
    """A sensors table with the numbers of `preset` written out where it gives none: a key of
    `under` (the [sensors] table a robot's own merges over, as given) first."""
    from ._hardware import PRESETS, SENSOR_CHANNELS

    out = dict(table)
    for name in ("noise", "quantum"):
        given = dict(out.get(name, {}))
        below = (under or {}).get(name, {})
        for c in SENSOR_CHANNELS:
            given.setdefault(c, below.get(c, PRESETS[preset][name][c]))
        out[name] = given
    counts = out.get("encoder_counts", (under or {}).get("encoder_counts"))
    counts = counts if counts is not None else PRESETS[preset]["encoder_counts"]
    if counts is not None:
        out["encoder_counts"] = counts
    return out


def _resolve_sensor_presets(scn: Scenario, data: dict) -> bool:
    """The numbers of each sensors `preset` written out (the preset's name kept, now changing
    nothing), so that a resolved scenario says what each follower's sensors were. [sensors]'
    encoder count is left to its preset when a robot names a preset of its own: that robot's
    'no encoders' could not be written as a number."""
    base = data.get("sensors")
    own_presets = [(k, r["sensors"]) for k, r in enumerate(data["robots"])
                   if "preset" in r.get("sensors", {})]  # fmt: skip
    if base is None and not own_presets:
        return False
    given = dict(base or {})
    for k, table in own_presets:
        data["robots"][k]["sensors"] = _filled(table, table["preset"], given)
    if base is not None:
        filled = _filled(base, base.get("preset", "ideal"))
        if own_presets and "encoder_counts" not in base:
            filled.pop("encoder_counts", None)
        data["sensors"] = filled
    return True


def _signal_slots(data: dict):
    """(key path, parent container, key) of every signal in the scenario data."""
    leader = data["leader"]
    for field in ("v", "omega"):
        for i in range(len(leader.get(field, []))):
            yield f"leader.{field}[{i}]", leader[field], i
    for group in ("attacks", "disturbances"):
        for i, entry in enumerate(data.get(group, [])):
            if "signal" in entry:  # a packet attack (dos, replay) has none
                yield f"{group}[{i}].signal", entry, "signal"


def _resolve_signals(scn: Scenario, data: dict) -> bool:
    changed = False
    for path, parent, key in _signal_slots(data):
        if parent[key]["kind"] == "random":
            parent[key] = _multisine(parent[key], rng_for(scn.sim.seed, "signal", path))
            changed = True
    return changed


def _multisine(spec: dict, rng: np.random.Generator) -> dict:
    """A `random` signal drawn: one frequency uniform in each of `components` equal sub-bands
    of [0, cutoff] (spread over the band), phases uniform in [0, 2 pi), amplitudes positive
    weights uniform in [0.5, 1] scaled so that they sum to `bound`, hence |a(t)| <= bound."""
    n, cutoff, bound = spec["components"], spec["cutoff"], spec["bound"]
    frequencies = cutoff * (np.arange(n) + rng.uniform(size=n)) / n
    phases = rng.uniform(0.0, 2.0 * math.pi, size=n)
    weights = rng.uniform(0.5, 1.0, size=n)
    return {
        "kind": "multisine",
        "amplitudes": (bound * weights / weights.sum()).tolist(),
        "frequencies": frequencies.tolist(),
        "phases": phases.tolist(),
        "start": spec["start"],
        "end": spec["end"],
    }


def _resolve_path(scn: Scenario, data: dict) -> bool:
    """A waypoint path becomes v = speed on [0, arrival) and one constant omega per arc."""
    path = scn.leader.path
    if path is None:
        return False
    arcs, arrival = waypoint_profile(path.points, path.speed, path.turn_radius)
    leader = data["leader"]
    del leader["path"]
    leader["v"] = [{"kind": "constant", "value": path.speed, "start": 0.0, "end": arrival}]
    leader["omega"] = [
        {"kind": "constant", "value": arc.omega, "start": arc.start, "end": arc.end} for arc in arcs
    ]
    return True


def _toml_safe(obj):
    if isinstance(obj, dict):
        return {k: _toml_safe(v) for k, v in obj.items() if not (isinstance(v, dict) and not v)}
    if isinstance(obj, list):
        return [_toml_safe(v) for v in obj]
    if isinstance(obj, float) and math.isnan(obj):
        return "nan"
    return obj
