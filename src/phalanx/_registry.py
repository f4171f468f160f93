"""The kinds a scenario file can name: controllers, plants and signals.

A kind is a name (`controller = { kind = "secure" }`), the class that implements it, a pydantic
model of its scenario options, and a function that builds the implementation from validated
options. phalanx registers its own kinds; a user adds more with `phalanx.register_controller`
(or `register_plant`, `register_signal`), or an installed package declares them under the
entry-point groups `phalanx.controllers`, `phalanx.plants`, `phalanx.signals`.

These registries are the one piece of process-wide state phalanx keeps (docs/plugins.md):
add-only and keyed by kind, so a second registration of a kind is an error, as a second entry
point of one name would be; nothing a simulation computes is stored here.

An entry point's name is the kind and its value a function without arguments that registers
it, e.g. in the plug-in's pyproject.toml:

    [project.entry-points."phalanx.controllers"]
    my-pd = "phalanx_pd:register"

It is loaded the first time a scenario names the kind (or when every kind is listed).
"""

from __future__ import annotations

import importlib
import re
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any, Literal

import pydantic

from ._errors import PluginError

_KIND_NAME = re.compile(r"^[a-z0-9][a-z0-9_-]*$")


@dataclass(frozen=True)
class Kind:
    """One registered kind."""

    name: str
    implementation: type[Any]  # the controller / plant / signal class
    options: type[pydantic.BaseModel]  # its scenario options, as registered
    table: type[pydantic.BaseModel]  # the validated scenario table: the options plus `kind`
    build: Callable[..., Any]  # validated table (+ context) -> an implementation instance
    origin: str  # "phalanx", the registering module, or "entry point <name> (<package>)"


def _load(ref: str):
    module, _, attr = ref.partition(":")
    obj = importlib.import_module(module)
    return getattr(obj, attr) if attr else obj


@dataclass
class Registry:
    """The kinds of one sort of thing (`what`: "controller", "plant" or "signal")."""

    what: str
    group: str  # the entry-point group
    builtins: str  # the module that registers phalanx's own kinds (imported on first use)
    base: str  # "module:Class" every implementation must subclass
    table_base: str  # "module:Class" of the scenario tables of this registry
    default_build: Callable[[type], Callable[..., Any]]
    _kinds: dict[str, Kind] = field(default_factory=dict)
    _ready: bool = False
    _entry_points_tried: set[str] = field(default_factory=set)

    def _ensure_builtins(self) -> None:
        if not self._ready:
            self._ready = True
            importlib.import_module(self.builtins)

    def register(
        self,
        name: str,
        implementation: type,
        options: type[pydantic.BaseModel],
        build: Callable[..., Any] | None = None,
        origin: str | None = None,
    ) -> Kind:
        """Add a kind; an error if `name` is taken or the classes do not fit."""
        if origin != "phalanx":
            self._ensure_builtins()
        if not isinstance(name, str) or not _KIND_NAME.match(name):
            raise PluginError(
                f"{self.what} kind {name!r}: a kind is a lowercase name of letters, digits, "
                "'-' and '_' (e.g. 'my-pd')"
            )
        if name in self._kinds:
            raise PluginError(
                f"{self.what} kind {name!r} is already registered (by {self._kinds[name].origin});"
                " kinds cannot be replaced: choose another name"
            )
        base = _load(self.base)
        if not (isinstance(implementation, type) and issubclass(implementation, base)):
            raise PluginError(
                f"{self.what} kind {name!r}: {implementation!r} is not a subclass of "
                f"phalanx.{base.__name__}"
            )
        if not (isinstance(options, type) and issubclass(options, pydantic.BaseModel)):
            raise PluginError(
                f"{self.what} kind {name!r}: the options {options!r} are not a pydantic model "
                "(a pydantic.BaseModel subclass)"
            )
        table = self._table_model(name, options)
        kind = Kind(
            name=name,
            implementation=implementation,
            options=options,
            table=table,
            build=build if build is not None else self.default_build(implementation),
            origin=origin or typing.cast(str, getattr(implementation, "__module__", "?")),
        )
        self._kinds[name] = kind
        return kind

    def _table_model(self, name: str, options: type[pydantic.BaseModel]):
        """The options as a scenario table: a `kind` field fixed to `name`, unknown keys
        refused and the table frozen, as every table of a scenario file."""
        table_base = _load(self.table_base)
        declared = options.model_fields.get("kind")
        if declared is not None:
            if typing.get_args(declared.annotation) != (name,):
                raise PluginError(
                    f"{self.what} kind {name!r}: the options declare `kind` as "
                    f"{declared.annotation!r}; leave it out (phalanx adds it) or make it "
                    f"Literal[{name!r}]"
                )
            if issubclass(options, table_base):
                return options
        namespace = {
            "__annotations__": {"kind": Literal[name]},
            "kind": name,
            "__module__": options.__module__,
            "__doc__": options.__doc__,
            "model_config": pydantic.ConfigDict(extra="forbid", frozen=True),
        }
        bases = (options, table_base) if not issubclass(options, table_base) else (options,)
        try:
            return type(options.__name__, bases, namespace)
        except (TypeError, pydantic.PydanticUserError) as exc:
            raise PluginError(f"{self.what} kind {name!r}: unusable options model: {exc}") from None

    def get(self, name: str) -> Kind | None:
        """The kind `name`, loading an entry point of that name if it is not registered yet."""
        self._ensure_builtins()
        if name not in self._kinds and name not in self._entry_points_tried:
            self._entry_points_tried.add(name)
            for ep in metadata.entry_points(group=self.group, name=name):
                self._load_entry_point(ep)
        return self._kinds.get(name)

    def names(self) -> tuple[str, ...]:
        """Every kind: phalanx's own first, then the registered and installed ones."""
        self._ensure_builtins()
        for ep in metadata.entry_points(group=self.group):
            if ep.name not in self._kinds and ep.name not in self._entry_points_tried:
                self._entry_points_tried.add(ep.name)
                self._load_entry_point(ep)
        return tuple(self._kinds)

    def tables(self) -> dict[str, type[pydantic.BaseModel]]:
        """{kind: table model} of the kinds registered so far (no entry points loaded)."""
        self._ensure_builtins()
        return {k: v.table for k, v in self._kinds.items()}

    def registered_here(self) -> list[Kind]:
        """Kinds registered by `register_*` calls in this process (not phalanx's own, not entry
        points): what a sweep ships to its workers, which start without them."""
        return [
            k
            for k in self._kinds.values()
            if k.origin != "phalanx" and not k.origin.startswith("entry point")
        ]

    def _load_entry_point(self, ep: metadata.EntryPoint) -> None:
        package = ep.dist.name if ep.dist is not None else "unknown package"
        origin = f"entry point {ep.name} ({package})"
        try:
            hook = ep.load()
            before = set(self._kinds)
            hook()
        except PluginError:
            raise
        except Exception as exc:  # a broken plug-in must not look like a phalanx bug
            raise PluginError(
                f"{self.what} kind {ep.name!r}: the entry point {ep.value!r} of {package} "
                f"failed: {type(exc).__name__}: {exc}"
            ) from None
        if ep.name not in self._kinds:
            raise PluginError(
                f"{self.what} kind {ep.name!r}: the entry point {ep.value!r} of {package} did "
                f"not register it (it should call phalanx.register_{self.what}({ep.name!r}, ...))"
            )
        for name in set(self._kinds) - before:
            kind = self._kinds[name]
            self._kinds[name] = Kind(**{**kind.__dict__, "origin": origin})


def _arrays(value):
    """Validated option values as engine leaves: floats and lists of numbers become float64
    arrays (they may vary per follower and be differentiated); ints, bools and strings stay
    Python values (static: they fix the program's structure)."""
    import jax.numpy as jnp
    import numpy as np

    if isinstance(value, float):
        return jnp.asarray(value, dtype=jnp.float64)
    if (
        isinstance(value, list)
        and value
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in np.ravel(value))
    ):
        return jnp.asarray(np.asarray(value, dtype=np.float64))
    if isinstance(value, dict):
        return {k: _arrays(v) for k, v in value.items()}
    return value


def _fields(table: pydantic.BaseModel) -> dict[str, Any]:
    return {k: _arrays(v) for k, v in table.model_dump(exclude={"kind"}).items()}


def _by_name_controller(implementation: type) -> Callable[..., Any]:
    def build(table):
        return implementation(**_fields(table))

    return build


def _by_name_plant(implementation: type) -> Callable[..., Any]:
    def build(table, body):
        return implementation(**_fields(table))

    return build


DETECTOR_THRESHOLD_KEYS = ("threshold", "calibration")  # the [detector] table's own keys ...
DETECTOR_RESIDUAL_KEYS = ("process_noise", "heading_noise", "floor")  # ... and its residual's
DETECTOR_TABLE_KEYS = DETECTOR_THRESHOLD_KEYS + DETECTOR_RESIDUAL_KEYS


def _by_name_detector(implementation: type) -> Callable[..., Any]:
    def build(table, threshold):
        fields = _fields(table)
        for common in DETECTOR_TABLE_KEYS:
            fields.pop(common, None)  # the [detector] table's own keys, not the detector's
        return implementation(threshold=threshold, **fields)

    return build


SAFETY_TABLE_KEYS = ("robots", "look_ahead", "sensing_range")  # the [safety] table's own keys


def _by_name_safety_filter(implementation: type) -> Callable[..., Any]:
    def build(table):
        fields = _fields(table)
        for common in SAFETY_TABLE_KEYS:
            fields.pop(common, None)  # the [safety] table's own keys, not the filter's
        return implementation(**fields)

    return build


def _by_name_signal(implementation: type) -> Callable[..., Any]:
    def build(table, t_final):
        return implementation(**_fields(table))

    return build


controllers = Registry(
    what="controller",
    group="phalanx.controllers",
    builtins="phalanx.scenario._controllers",
    base="phalanx.control._base:FollowerController",
    table_base="phalanx.scenario._kinds:ControllerTable",
    default_build=_by_name_controller,
)
plants = Registry(
    what="plant",
    group="phalanx.plants",
    builtins="phalanx.scenario._plants",
    base="phalanx.plants._base:Plant",
    table_base="phalanx.scenario._kinds:PlantTable",
    default_build=_by_name_plant,
)
signals = Registry(
    what="signal",
    group="phalanx.signals",
    builtins="phalanx.scenario._signal_kinds",
    base="phalanx._signals:Signal",
    table_base="phalanx.scenario._kinds:SignalTable",
    default_build=_by_name_signal,
)
detectors = Registry(
    what="detector",
    group="phalanx.detectors",
    builtins="phalanx.scenario._detectors",
    base="phalanx.detect._detectors:Detector",
    table_base="phalanx.scenario._kinds:DetectorTable",
    default_build=_by_name_detector,
)
safety_filters = Registry(
    what="safety_filter",
    group="phalanx.safety_filters",
    builtins="phalanx.scenario._safety_kinds",
    base="phalanx.safety._filter:SafetyFilter",
    table_base="phalanx.scenario._kinds:SafetyTable",
    default_build=_by_name_safety_filter,
)
