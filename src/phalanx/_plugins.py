"""Your own controllers, plants and signals: register a kind, then name it in a scenario.

    class PD(px.FollowerController): ...              # the engine object (an equinox Module)
    class PDOptions(pydantic.BaseModel):              # its scenario keys, validated
        kp: float = 3.0
    px.register_controller("my-pd", PD, PDOptions)
    # controller = { kind = "my-pd", kp = 4 } in a scenario file, --controllers secure,my-pd

The options model gets a `kind` key and refuses unknown keys, as every table of a scenario
file does; errors name the key with a "did you mean". `build(options)` makes the engine object
for one robot; by default the options' fields are passed by name (floats and lists of numbers
as float64 arrays, which may differ per robot and be differentiated; ints, bools and strings
unchanged, to be declared static). Robots of equal structure are stacked and vmapped.

An installed package registers its kinds through the entry-point groups `phalanx.controllers`,
`phalanx.plants`, `phalanx.signals` and `phalanx.detectors` (the name is the kind, the value a
function without arguments that calls the register function), loaded when a scenario first
names the kind; see examples/plugin-controller/ and docs/plugins.md.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pydantic

from . import _registry


def register_controller(
    kind: str,
    controller: type,
    options: type[pydantic.BaseModel],
    *,
    build: Callable[[Any], Any] | None = None,
) -> None:
    """Make `controller = { kind = "<kind>", ... }` usable in scenarios, `compare` and sweeps.

    `controller`: a `phalanx.FollowerController` subclass; `options`: a pydantic model of its
    scenario keys; `build(options)`: the controller of one follower from its validated
    options (default: the fields by name). A kind is registered once (PluginError otherwise)."""
    _registry.controllers.register(kind, controller, options, build)


def register_plant(
    kind: str,
    plant: type,
    options: type[pydantic.BaseModel],
    *,
    build: Callable[[Any, Any], Any] | None = None,
) -> None:
    """Make `plant = "<kind>"` (or a table with its options) usable for any robot.

    `plant`: a `phalanx.Plant` subclass; `build(options, body)`: the plant of one robot from
    its options and its physical parameters (`body`: the scenario's robot_params merged with
    the robot's params; default: the options' fields by name)."""
    _registry.plants.register(kind, plant, options, build)


def register_signal(
    kind: str,
    signal: type,
    options: type[pydantic.BaseModel],
    *,
    build: Callable[[Any, float], Any] | None = None,
) -> None:
    """Make `{ kind = "<kind>", ... }` usable wherever a scenario takes a signal of time
    (attacks, disturbances, leader commands).

    `signal`: a `phalanx.Signal` subclass (zero outside [start, end)); every signal table has
    `start` and `end`; `build(options, t_final)`: the signal from its options (default: the
    fields by name, start and end included)."""
    _registry.signals.register(kind, signal, options, build)


def register_detector(
    kind: str,
    detector: type,
    options: type[pydantic.BaseModel],
    *,
    build: Callable[[Any, float], Any] | None = None,
) -> None:
    """Make `[detector] kind = "<kind>"` usable in scenarios, `phalanx calibrate` and
    `phalanx detect`.

    `detector`: a `phalanx.Detector` subclass (its `threshold` field, `init`, `update` and,
    if it keeps memory across an alarm, `after_alarm`); `options`: a pydantic model of its own
    scenario keys (the [detector] table's threshold, calibration and residual keys are
    phalanx's); `build(options, threshold)`: the detector from its options (default: the
    fields by name)."""
    _registry.detectors.register(kind, detector, options, build)


def register_safety_filter(
    kind: str,
    safety_filter: type,
    options: type[pydantic.BaseModel],
    *,
    build: Callable[[Any], Any] | None = None,
) -> None:
    """Make `[safety] kind = "<kind>"` usable in scenarios (docs/safety.md).

    `safety_filter`: a `phalanx.SafetyFilter` subclass (`__call__(scene, tau_nominal)`
    returning a `phalanx.safety.Filtered`); `options`: a pydantic model of its own scenario
    keys (the [safety] table's robots, look_ahead and sensing_range are phalanx's);
    `build(options)`: the filter from its options (default: the fields by name)."""
    _registry.safety_filters.register(kind, safety_filter, options, build)


def controller_kinds() -> tuple[str, ...]:
    """Every controller kind a scenario can name: phalanx's own, registered and installed."""
    return _registry.controllers.names()


def plant_kinds() -> tuple[str, ...]:
    """Every plant kind a scenario can name."""
    return _registry.plants.names()


def signal_kinds() -> tuple[str, ...]:
    """Every signal kind a scenario can name."""
    return _registry.signals.names()


def detector_kinds() -> tuple[str, ...]:
    """Every detector kind a scenario's [detector] table can name."""
    return _registry.detectors.names()


def safety_filter_kinds() -> tuple[str, ...]:
    """Every safety filter kind a scenario's [safety] table can name."""
    return _registry.safety_filters.names()
