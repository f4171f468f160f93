"""The closed loop of the whole fleet and its engines.

The continuous engine integrates the paper's ODE (every controller state with the plants) with
diffrax (sim/_simulate.py); the sampled-data engines run the step of sim/_step.py, one event
at a time: `sense` (what each follower's sensors and network give it), `control` (each due
follower's controller: `control_step` for one), `advance` (the bodies move under the held
commands). The names below are that seam's public face (docs/plugins.md, "The step"); the
modules behind them are private.
"""

from ._closed_loop import ClosedLoop, FleetState, Record, Snapshot, record_of
from ._driver import Failure, Piece, Trajectory, drive
from ._host_loop import HostStepper, integrate_host
from ._packing import Layout
from ._sampled import Events, event_table, integrate_sampled, run_event_table, substeps
from ._simulate import Guards, failed_at_start
from ._step import (
    Bodies,
    ControlOutput,
    Hardware,
    SampledSettings,
    Sensed,
    Stepping,
    StepState,
    advance,
    control,
    control_all,
    control_step,
    event,
    failure_of,
    initial_state,
    sense,
)

__all__ = [
    "Bodies",
    "ClosedLoop",
    "ControlOutput",
    "Events",
    "Failure",
    "FleetState",
    "Guards",
    "Hardware",
    "HostStepper",
    "Layout",
    "Piece",
    "Record",
    "SampledSettings",
    "Sensed",
    "Snapshot",
    "StepState",
    "Stepping",
    "Trajectory",
    "advance",
    "control",
    "control_all",
    "control_step",
    "drive",
    "event",
    "event_table",
    "failed_at_start",
    "failure_of",
    "initial_state",
    "integrate_host",
    "integrate_sampled",
    "record_of",
    "run_event_table",
    "sense",
    "substeps",
]
