"""The errors phalanx raises on purpose, all under one base class.

Every error here says what is wrong in words a user can act on (the file, key, robot or time).
The command line prints it on one line and exits with its `exit_code`: 2 for input that cannot
be used, 1 for a computation that failed (what was computed is kept).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

if TYPE_CHECKING:
    import xarray as xr


class PhalanxError(Exception):
    """Base class of every error phalanx raises on purpose."""

    exit_code: ClassVar[int] = 2


@dataclass(frozen=True)
class Problem:
    """One problem of a scenario: the key path (empty: the whole file) and what is wrong."""

    path: str
    message: str


class Problems(PhalanxError):
    """Base of the errors that carry every problem of one file: `source` names it, `problems`
    lists them, `render()` gives one `source: key.path: message` line per problem."""

    def __init__(self, source: str, problems: list[Problem]):
        self.source = source
        self.problems = problems
        super().__init__(self.render())

    def render(self) -> str:
        return "\n".join(
            f"{self.source}: {p.path}: {p.message}" if p.path else f"{self.source}: {p.message}"
            for p in self.problems
        )


class ScenarioError(Problems):
    """A scenario that cannot be used; `problems` lists every issue found, `source` names the
    file (or bundled scenario) they are in."""


class SweepError(PhalanxError):
    """A sweep file that cannot be used, or a sweep that cannot start (message: one
    `file: key.path: problem` line per problem)."""


class StoreError(PhalanxError):
    """A sweep store that cannot be read or resumed."""


class ResultError(PhalanxError):
    """A file that is not a readable phalanx result."""


class AnimationError(PhalanxError):
    """An animation that cannot be written (format, missing encoder, empty result)."""


class ExportError(PhalanxError):
    """An export that cannot be done as asked (`phalanx export`): an unknown format, a package
    of the `export` extra missing, a result without samples."""


class FleetError(PhalanxError):
    """A fleet run (`phalanx fleet`, docs/fleet.md) that cannot start or go on: a robot that
    refused to start (no key), a process that was lost or went quiet, a link no attack names."""


class KeyFileError(PhalanxError):
    """Fleet keys that cannot be written or used (`phalanx keys`): the file and the problem."""


class PlotError(PhalanxError):
    """A figure that cannot be drawn as asked (e.g. the wrong number of axes)."""


class DetectionError(PhalanxError):
    """A detector, calibration or detection study that cannot be set up as asked (an unknown
    kind, a bad option, a false-alarm rate the runs cannot measure)."""


class AttackError(PhalanxError):
    """An attack synthesis that cannot be set up as asked (reach, budget, objective, options)
    or resumed (`phalanx attack --resume` of another problem)."""


class EnvError(PhalanxError, ValueError):
    """An environment (phalanx.env) that cannot be made as asked, or an action it cannot take."""


class PluginError(PhalanxError):
    """A controller, plant or signal kind that cannot be registered or loaded."""


class SimulationError(PhalanxError):
    """A run that stopped early: a guard tripped (leader-follower distance, speed, position,
    a non-finite state) or the solver failed. (Ctrl-C is RunInterrupted, a KeyboardInterrupt.)

    `dataset` holds every sample computed up to `time` (the result layout, status "failed");
    `robot` is the robot id it is attributed to (None: not attributable to one robot),
    `quantity` what went wrong (e.g. "leader-follower distance l") and `reason` why.
    """

    exit_code: ClassVar[int] = 1

    def __init__(
        self,
        message: str,
        dataset: xr.Dataset,
        robot: int | None,
        quantity: str,
        time: float,
        reason: str,
    ):
        super().__init__(message)
        self.dataset = dataset
        self.robot = robot
        self.quantity = quantity
        self.time = time
        self.reason = reason


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) during a run: a KeyboardInterrupt, so that whoever catches those (a
    notebook, the command line) sees one, carrying what was computed before it.

    `time` is the simulated time the run had reached; `trajectory` the samples of the chunks
    completed before it (a `sim._simulate.Trajectory` with its failure "interrupted by the
    user"), None if no chunk was (the program was still being traced or compiled); `dataset`
    the same samples in the result layout where the caller had the scenario to make it (None
    otherwise)."""

    def __init__(self, time: float, trajectory: Any = None):
        super().__init__(f"interrupted by the user at t = {time:g} s")
        self.time = time
        self.trajectory = trajectory
        self.dataset: xr.Dataset | None = None
