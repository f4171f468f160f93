"""phalanx: secure leader-follower formations of nonholonomic mobile robots under deception
attacks (Mathematics 2021, 9(18), 2190), as a library and the `phalanx` command.

    import phalanx as px
    scn = px.load_scenario("paper-sine", set={"sim.t_final": 20})
    ds = px.simulate(scn)            # an xarray.Dataset (docs/results.md)
    px.metrics(ds)                   # a pandas DataFrame, one row per follower

Everything public is re-exported here and listed in `__all__`; every other module is private
and may change. Importing phalanx leaves JAX's global configuration alone: phalanx's own calls
run in float64, scoped to the call (phalanx/_config.py).
"""

__version__ = "0.1.0"

# typing's constant, not typing itself: the console script (cli.main) can catch a Ctrl-C only
# once this package is imported, so the package imports nothing (typing alone takes tens of ms)
TYPE_CHECKING = False

__all__ = [
    "AnimationError",
    "AttackError",
    "AttackSynthesis",
    "AttackTrace",
    "BuiltScenario",
    "Calibration",
    "Comparison",
    "ControllerSignals",
    "DetectionError",
    "DetectionStudy",
    "Detector",
    "ExportError",
    "FleetError",
    "FollowerController",
    "KeyFileError",
    "Measurement",
    "MetricWarning",
    "Oracle",
    "PhalanxError",
    "Plant",
    "PlotError",
    "PluginError",
    "Problem",
    "Replay",
    "ResultError",
    "RunInterrupted",
    "SafetyFilter",
    "Scenario",
    "ScenarioError",
    "ScenarioWarning",
    "Signal",
    "SimulationError",
    "StoreError",
    "SweepError",
    "SweepPlan",
    "SweepReport",
    "SweepSummary",
    "Window",
    "__version__",
    "animate",
    "build",
    "bundled_scenarios",
    "bundled_sweeps",
    "calibrate_detector",
    "collisions",
    "compare",
    "controller_kinds",
    "detector_kinds",
    "enable_compilation_cache",
    "env",
    "evaluate_detectors",
    "export",
    "load_scenario",
    "load_sweep",
    "metrics",
    "open_result",
    "open_sweep",
    "plant_kinds",
    "plots",
    "register_controller",
    "register_detector",
    "register_plant",
    "register_safety_filter",
    "register_signal",
    "replay",
    "report",
    "run_fleet",
    "run_sweep",
    "safety_filter_kinds",
    "safety_metrics",
    "save",
    "signal_kinds",
    "sim",
    "simulate",
    "solve_chunk",
    "summarize_sweep",
    "synthesize_attack",
    "write_keys",
]

_LAZY = {  # public name -> (private module, name there); imported on first use
    "detector_kinds": ("._plugins", "detector_kinds"),
    "register_detector": ("._plugins", "register_detector"),
    "register_safety_filter": ("._plugins", "register_safety_filter"),
    "safety_filter_kinds": ("._plugins", "safety_filter_kinds"),
    "SafetyFilter": (".safety._filter", "SafetyFilter"),
    "safety_metrics": (".analysis._safety", "safety_metrics"),
    "collisions": (".analysis._safety", "collisions"),
    "evaluate_detectors": (".detection._evaluate", "evaluate"),
    "calibrate_detector": (".detection._calibrate", "calibrate"),
    "Detector": (".detect._detectors", "Detector"),
    "DetectionStudy": (".detection._evaluate", "DetectionStudy"),
    "DetectionError": ("._errors", "DetectionError"),
    "Calibration": (".detection._calibrate", "Calibration"),
    "AnimationError": ("._errors", "AnimationError"),
    "AttackError": ("._errors", "AttackError"),
    "AttackSynthesis": (".attack._synthesize", "AttackSynthesis"),
    "AttackTrace": (".attack._objective", "Trace"),
    "BuiltScenario": (".scenario._build", "BuiltScenario"),
    "Comparison": (".sweep._compare", "Comparison"),
    "ControllerSignals": (".control._base", "ControllerSignals"),
    "ExportError": ("._errors", "ExportError"),
    "FleetError": ("._errors", "FleetError"),
    "KeyFileError": ("._errors", "KeyFileError"),
    "FollowerController": (".control._base", "FollowerController"),
    "Measurement": (".control._base", "Measurement"),
    "Oracle": (".control._base", "Oracle"),
    "PhalanxError": ("._errors", "PhalanxError"),
    "Plant": (".plants._base", "Plant"),
    "PlotError": ("._errors", "PlotError"),
    "PluginError": ("._errors", "PluginError"),
    "Problem": ("._errors", "Problem"),
    "Replay": (".sweep._replay", "Replay"),
    "ResultError": ("._errors", "ResultError"),
    "RunInterrupted": ("._errors", "RunInterrupted"),
    "Scenario": (".scenario._schema", "Scenario"),
    "ScenarioError": ("._errors", "ScenarioError"),
    "ScenarioWarning": ("._warnings", "ScenarioWarning"),
    "Signal": ("._signals", "Signal"),
    "SimulationError": ("._errors", "SimulationError"),
    "StoreError": ("._errors", "StoreError"),
    "SweepError": ("._errors", "SweepError"),
    "SweepPlan": (".sweep._spec", "SweepPlan"),
    "SweepReport": (".sweep._runner", "SweepReport"),
    "SweepSummary": (".sweep._summary", "SweepSummary"),
    "animate": (".io._animate", "write_animation"),
    "build": ("._simulation", "build"),
    "bundled_scenarios": (".scenario._load", "bundled_scenarios"),
    "bundled_sweeps": (".sweep._spec", "bundled_sweeps"),
    "compare": (".sweep._compare", "compare"),
    "controller_kinds": ("._plugins", "controller_kinds"),
    "enable_compilation_cache": ("._config", "enable_compilation_cache"),
    "export": (".io._export", "export_result"),
    "load_scenario": (".scenario._load", "load_scenario"),
    "load_sweep": (".sweep._spec", "load_sweep"),
    "metrics": (".analysis._metrics", "metrics"),
    "MetricWarning": (".analysis._metrics", "MetricWarning"),
    "Window": (".analysis._metrics", "Window"),
    "open_result": (".io._results", "open_result"),
    "open_sweep": (".sweep._summary", "open_sweep"),
    "plant_kinds": ("._plugins", "plant_kinds"),
    "env": (".env", None),
    "plots": (".plots", None),
    "sim": (".sim", None),
    "register_controller": ("._plugins", "register_controller"),
    "register_plant": ("._plugins", "register_plant"),
    "register_signal": ("._plugins", "register_signal"),
    "replay": (".sweep._replay", "replay"),
    "report": (".reports", "report"),
    "run_fleet": (".fleet._orchestrator", "run_fleet"),
    "run_sweep": (".sweep._runner", "run_sweep"),
    "write_keys": (".fleet._keys", "write_keys"),
    "save": (".io._results", "save"),
    "signal_kinds": ("._plugins", "signal_kinds"),
    "simulate": ("._simulation", "simulate"),
    "solve_chunk": ("._simulation", "solve_chunk"),
    "summarize_sweep": (".sweep._summary", "summarize_sweep"),
    "synthesize_attack": (".attack._synthesize", "synthesize_attack"),
}


def __getattr__(name: str):
    """Import a public name on first use, so that `import phalanx` (and the command, which sets
    JAX's process options before JAX starts) stays cheap."""
    if name not in _LAZY:
        raise AttributeError(f"module 'phalanx' has no attribute {name!r}")
    import importlib

    module, attr = _LAZY[name]
    value = importlib.import_module(module, __name__)
    value = value if attr is None else getattr(value, attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


def _register_with_gymnasium() -> None:
    """`import gymnasium as gym; import phalanx` registers phalanx's environments, so that
    gym.make("phalanx/Formation-v0", ...) finds them (Gymnasium 1.x has no plug-in entry
    points). Without gymnasium loaded this imports nothing (phalanx.env registers them too)."""
    import sys

    if "gymnasium.envs.registration" in sys.modules:
        from ._gymnasium import register_envs

        register_envs()


_register_with_gymnasium()

if TYPE_CHECKING:
    from . import env, plots, sim
    from ._config import enable_compilation_cache
    from ._errors import (
        AnimationError,
        AttackError,
        DetectionError,
        ExportError,
        FleetError,
        KeyFileError,
        PhalanxError,
        PlotError,
        PluginError,
        Problem,
        ResultError,
        RunInterrupted,
        ScenarioError,
        SimulationError,
        StoreError,
        SweepError,
    )
    from ._plugins import (
        controller_kinds,
        detector_kinds,
        plant_kinds,
        register_controller,
        register_detector,
        register_plant,
        register_safety_filter,
        register_signal,
        safety_filter_kinds,
        signal_kinds,
    )
    from ._signals import Signal
    from ._simulation import build, simulate, solve_chunk
    from ._warnings import ScenarioWarning
    from .analysis._metrics import MetricWarning, Window, metrics
    from .analysis._safety import collisions, safety_metrics
    from .attack._objective import Trace as AttackTrace
    from .attack._synthesize import AttackSynthesis, synthesize_attack
    from .control._base import ControllerSignals, FollowerController, Measurement, Oracle
    from .detect._detectors import Detector
    from .detection._calibrate import Calibration
    from .detection._calibrate import calibrate as calibrate_detector
    from .detection._evaluate import DetectionStudy
    from .detection._evaluate import evaluate as evaluate_detectors
    from .fleet._keys import write_keys
    from .fleet._orchestrator import run_fleet
    from .io._animate import write_animation as animate
    from .io._export import export_result as export
    from .io._results import open_result, save
    from .plants._base import Plant
    from .reports import report
    from .safety._filter import SafetyFilter
    from .scenario._build import BuiltScenario
    from .scenario._load import bundled_scenarios, load_scenario
    from .scenario._schema import Scenario
    from .sweep._compare import Comparison, compare
    from .sweep._replay import Replay, replay
    from .sweep._runner import SweepReport, run_sweep
    from .sweep._spec import SweepPlan, bundled_sweeps, load_sweep
    from .sweep._summary import SweepSummary, open_sweep, summarize_sweep
