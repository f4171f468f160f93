"""Validation errors as the user's problems: each at the file's key path (`attacks[0].signal.
amplitude`), unknown keys with a "did you mean" and the keys allowed there, tags of tagged tables
left out of the path.

A location is walked through the schema to find the model that owns a key; a table chosen by
its `kind` (scenario/_kinds.py) is the registered kind's model.
"""

from __future__ import annotations

import difflib
import types
import typing

import pydantic

from .._errors import Problem
from ._kinds import kind_model


class ScenarioConsistencyError(ValueError):
    """Cross-field problems of a validated model, each (key path, message)."""

    def __init__(self, problems: list[tuple[str, str]]):
        self.problems = problems
        super().__init__("; ".join(f"{k}: {m}" for k, m in problems))


def _format_loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def shortened(text: str, limit: int = 60) -> str:
    """`text` cut to about `limit` characters (a 400-digit integer is not read, it is seen)."""
    if len(text) <= limit:
        return text
    return f"{text[: limit // 2]}...{text[-limit // 4 :]} ({len(text)} characters)"


def did_you_mean(word: str | int, options) -> str:
    close = difflib.get_close_matches(str(word), [str(o) for o in options], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _walk(loc: tuple, root):
    """Follow `loc` through the schema from `root`: (model class owning the last key or None,
    display loc). Tags that pydantic adds to locations inside tagged unions are dropped."""
    tp, shown = _walk_type(loc, root)
    return (tp if hasattr(tp, "model_fields") else None), shown


def _walk_type(loc: tuple, root):
    """(the unwrapped type at `loc`, a {tag: member} dict for a tagged union; display loc)."""
    model: typing.Any = root
    shown: list = []
    for part in loc:
        if isinstance(part, int):
            shown.append(part)
            continue
        tp = _unwrap(model)
        if isinstance(tp, dict) and part in tp:  # a tagged union: `part` is the tag
            model = tp[part]
            continue
        shown.append(part)
        if tp is None or not hasattr(tp, "model_fields") or part not in tp.model_fields:
            model = None
            continue
        model = tp.model_fields[part].annotation
    return _unwrap(model), tuple(shown)


def _unwrap(tp):
    """Strip Annotated / Optional / list wrappers; a union of models becomes {tag: member}, with
    the tags pydantic puts in error locations (the `Tag` of a union chosen by value shape,
    schema.tagged), and a table chosen by `kind` (scenario/_kinds.py) {kind: its model}."""
    while True:
        if kind_model(tp):
            return tp.registry.tables()
        origin = typing.get_origin(tp)
        if origin is typing.Annotated:
            tp = typing.get_args(tp)[0]
        elif origin in (list, tuple):
            tp = typing.get_args(tp)[0]
        elif origin in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            tags = dict(_tag_of(a) for a in args)
            tags.pop(None, None)
            if tags:
                return tags
            models = [a for a in args if hasattr(a, "model_fields")]
            tp = models[0] if models else args[0]
        else:
            return tp


def _tag_of(member) -> tuple:
    """(tag, type) of one member of a tagged union, (None, None) if it has no tag."""
    if typing.get_origin(member) is typing.Annotated:
        for meta in typing.get_args(member)[1:]:
            if isinstance(meta, pydantic.Tag):
                return meta.tag, typing.get_args(member)[0]
        return _tag_of(typing.get_args(member)[0])
    return None, None


def _key_names(model) -> list[str]:
    """The file's key names of a model (aliases such as `from` included)."""
    return [f.alias or k for k, f in model.model_fields.items()]


def _tag_message(err, root) -> str:
    """A table whose tag (`kind`, `dist`) is missing or unknown; lists the tags allowed there."""
    tags = _walk_type(tuple(err["loc"]), root)[0]
    key = "dist" if err.get("ctx", {}).get("discriminator") == "by_dist()" else "kind"
    allowed = [t for t in (tags if isinstance(tags, dict) else {}) if t not in _SHAPE_TAGS]
    if err["type"] == "union_tag_not_found":
        return f"missing key {key!r} (one of: {', '.join(allowed)})"
    what = "distribution" if key == "dist" else "kind"
    listed = ", ".join(repr(t) for t in allowed)
    return f"unknown {what} {err['ctx']['tag']!r}; expected one of {listed}"


_SHAPE_TAGS = ("number", "list", "none", "table")  # schema.tagged's tags for non-tables


def problems_from(exc: pydantic.ValidationError, root) -> list[Problem]:
    """Every error of `exc` (a validation of the model `root`) as a Problem with the file's key
    path: tags dropped, unknown keys with a "did you mean" and the allowed keys."""
    problems = []
    for err in exc.errors(include_url=False):
        loc = tuple(err["loc"])
        if err["type"] == "value_error" and isinstance(
            err.get("ctx", {}).get("error"), ScenarioConsistencyError
        ):
            base = _format_loc(_walk(loc, root)[1]) if loc else ""
            for path, msg in err["ctx"]["error"].problems:
                joined = f"{base}{path}" if path.startswith("[") else f"{base}.{path}"
                problems.append(Problem(joined if base else path, msg))
            continue
        path = _format_loc(_walk(loc, root)[1])
        if err["type"] == "extra_forbidden":
            owner = _walk(loc[:-1], root)[0]
            options = _key_names(owner) if owner is not None else []
            msg = f"unknown key {loc[-1]!r}{did_you_mean(loc[-1], options)}"
            if options:
                msg += f"; allowed: {', '.join(options)}"
        elif err["type"] == "missing":
            msg = "required key is missing"
        elif err["type"] in ("union_tag_invalid", "union_tag_not_found"):
            msg = _tag_message(err, root)
        else:
            msg = err["msg"]
            if msg.startswith("Value error, "):
                msg = msg[len("Value error, ") :]
            given = err.get("input")
            if not isinstance(given, dict | list) and err["type"] not in ("value_error",):
                msg += f" (got {shortened(repr(given))})"
        problems.append(Problem(path, msg))
    return problems
