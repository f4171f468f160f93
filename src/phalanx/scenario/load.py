"""Reading scenario files: TOML -> overrides (`--set`) -> validated Scenario, with every
problem reported at once as `file: key.path: message`, never as a traceback."""

from __future__ import annotations

import difflib
import math
import tomllib
import typing
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import pydantic
import tomli_w

from .schema import Scenario, ScenarioConsistencyError


@dataclass(frozen=True)
class Problem:
    path: str
    message: str


class ScenarioError(Exception):
    """A scenario that cannot be used; `problems` lists every issue found."""

    def __init__(self, source: str, problems: list[Problem]):
        self.source = source
        self.problems = problems
        super().__init__(self.render())

    def render(self) -> str:
        return "\n".join(
            f"{self.source}: {p.path}: {p.message}" if p.path else f"{self.source}: {p.message}"
            for p in self.problems
        )


# --------------------------------------------------------------------- bundled scenarios
def bundled_dir():
    return resources.files("phalanx.scenario") / "bundled"


def bundled_names() -> list[str]:
    return sorted(
        p.name[: -len(".toml")] for p in bundled_dir().iterdir() if p.name.endswith(".toml")
    )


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
    hint = _did_you_mean(name_or_path, bundled_names())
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
def _split_path(key: str) -> list[str | int]:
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
    """'a.b[2].c=value' -> ('a.b[2].c', value); the value is read as TOML, else as a string."""
    if "=" not in text:
        raise ValueError(f"--set expects key=value, got {text!r}")
    key, value = (s.strip() for s in text.split("=", 1))
    _split_path(key)
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value
    return key, parsed


def apply_overrides(data: dict, overrides: list[tuple[str, object]]) -> dict:
    for key, value in overrides:
        parts = _split_path(key)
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
        if isinstance(last, int):
            if not isinstance(node, list) or last >= len(node):
                raise ValueError(f"--set {key}: index [{last}] is out of range")
            node[last] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise ValueError(f"--set {key}: {last!r} is not inside a table")
    return data


# --------------------------------------------------------------------- validation
def _format_loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _did_you_mean(word: str, options) -> str:
    close = difflib.get_close_matches(str(word), [str(o) for o in options], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _walk(loc: tuple):
    """Follow `loc` through the schema: (model class owning the last key or None, display loc).
    Discriminator tags that pydantic adds for the signal unions are dropped from the display."""
    model: typing.Any = Scenario
    shown: list = []
    for part in loc:
        if isinstance(part, int):
            shown.append(part)
            continue
        tp = _unwrap(model)
        if isinstance(tp, dict):  # a discriminated union: `part` is the tag
            model = tp.get(part)
            continue
        shown.append(part)
        if tp is None or not hasattr(tp, "model_fields") or part not in tp.model_fields:
            model = None
            continue
        model = tp.model_fields[part].annotation
    tp = _unwrap(model)
    return (tp if hasattr(tp, "model_fields") else None), tuple(shown)


def _unwrap(tp):
    """Strip Annotated / Optional / list wrappers; a union of models becomes {tag: model}."""
    while True:
        origin = typing.get_origin(tp)
        if origin is typing.Annotated:
            tp = typing.get_args(tp)[0]
        elif origin in (list, tuple):
            tp = typing.get_args(tp)[0]
        elif origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            models = [a for a in args if hasattr(a, "model_fields")]
            if len(models) > 1:
                return {
                    typing.get_args(m.model_fields["kind"].annotation)[0]: m
                    for m in models
                    if "kind" in m.model_fields
                }
            tp = models[0] if models else args[0]
        else:
            return tp


def _problems_from(exc: pydantic.ValidationError) -> list[Problem]:
    problems = []
    for err in exc.errors(include_url=False):
        loc = tuple(err["loc"])
        if err["type"] == "value_error" and isinstance(
            err.get("ctx", {}).get("error"), ScenarioConsistencyError
        ):
            base = _format_loc(_walk(loc)[1]) if loc else ""
            for path, msg in err["ctx"]["error"].problems:
                problems.append(Problem(f"{base}.{path}" if base else path, msg))
            continue
        path = _format_loc(_walk(loc)[1])
        if err["type"] == "extra_forbidden":
            owner = _walk(loc[:-1])[0]
            options = list(owner.model_fields) if owner is not None else []
            msg = f"unknown key {loc[-1]!r}{_did_you_mean(loc[-1], options)}"
            if options:
                msg += f"; allowed: {', '.join(options)}"
        elif err["type"] == "missing":
            msg = "required key is missing"
        elif err["type"] == "union_tag_invalid":
            msg = (
                f"unknown kind {err['ctx']['tag']!r}; expected one of {err['ctx']['expected_tags']}"
            )
        elif err["type"] == "union_tag_not_found":
            msg = "missing key 'kind' (one of: constant, sine, cosine, pulses)"
        else:
            msg = err["msg"]
            if msg.startswith("Value error, "):
                msg = msg[len("Value error, ") :]
            given = err.get("input")
            if not isinstance(given, dict | list) and err["type"] not in ("value_error",):
                msg += f" (got {given!r})"
        problems.append(Problem(path, msg))
    return problems


def load_scenario(name_or_path: str, overrides: list[str] | None = None) -> Scenario:
    """Read, override and validate; raises ScenarioError listing every problem."""
    source, text = resolve_source(name_or_path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, [Problem("", f"is not valid TOML: {exc}")]) from None
    if not data:
        raise ScenarioError(source, [Problem("", "is empty")])
    try:
        parsed = [parse_override(o) for o in overrides or []]
        data = apply_overrides(data, parsed)
    except ValueError as exc:
        raise ScenarioError(source, [Problem("", str(exc))]) from None
    return validate_scenario(data, source)


def validate_scenario(data: dict, source: str = "<scenario>") -> Scenario:
    try:
        return Scenario.model_validate(data)
    except pydantic.ValidationError as exc:
        raise ScenarioError(source, _problems_from(exc)) from None


def scenario_to_toml(scenario: Scenario) -> str:
    """The fully resolved scenario (every default filled in) as TOML."""
    data = scenario.model_dump(mode="python", exclude_none=True)
    return tomli_w.dumps(_toml_safe(data))


def _toml_safe(obj):
    if isinstance(obj, dict):
        return {k: _toml_safe(v) for k, v in obj.items() if not (isinstance(v, dict) and not v)}
    if isinstance(obj, list):
        return [_toml_safe(v) for v in obj]
    if isinstance(obj, float) and math.isnan(obj):
        return "nan"
    return obj
