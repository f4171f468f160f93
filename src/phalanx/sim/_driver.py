"""The chunk driver every engine shares: a run is a sequence of chunks, each one compiled call
(the continuous engine's diffrax solve between two chunk boundaries, a block of the sampled
engine's events, a block of the host loop's events). The driver keeps the samples of each
chunk, reports progress, stops at the first failure with the samples up to it, and turns
Ctrl-C into RunInterrupted carrying what was computed, whenever it comes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import signal
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import Any, NamedTuple

import jax
import numpy as np

from .._errors import RunInterrupted


@dataclasses.dataclass(frozen=True)
class Failure:
    """Why and where a run stopped early."""

    time: float
    robot: int | None  # robot index (None: not attributable to one robot)
    quantity: str
    reason: str

    def message(self, robot_ids: tuple[int, ...] | None = None) -> str:
        who = ""
        if self.robot is not None:
            rid = robot_ids[self.robot] if robot_ids else self.robot
            who = f"robot {rid}: "
        return f"{who}{self.quantity} — {self.reason} at t = {self.time:.4f} s"


class Trajectory(NamedTuple):
    """Samples of a run. Times after a failure are dropped (only computed samples are kept)."""

    ts: np.ndarray  # (T,)
    record: Any  # a sim/_closed_loop.Record, leaves (T, ...)
    failure: Failure | None
    num_steps: int
    num_rejected: int


class Piece(NamedTuple):
    """What one chunk gave: its kept samples, its step counts, how far it got, and the failure
    that ended the run in it (None: the run goes on)."""

    record: Any  # a Record, numpy leaves (samples, ...)
    ts: np.ndarray  # (samples,) their times
    steps: int
    rejected: int
    reached: float  # [s] the simulated time at the chunk's end
    failure: Failure | None = None


class RunLog:
    """One run's samples, step counts and failure, collected piece by piece."""

    def __init__(self) -> None:
        self.pieces: list[Piece] = []
        self.failure: Failure | None = None

    def add(self, piece: Piece) -> bool:
        """Keep a chunk's piece; False if the run stopped in it."""
        self.pieces.append(piece)
        if piece.failure is not None:
            self.failure = piece.failure
        return piece.failure is None

    def interrupted(self, time: float) -> None:
        self.failure = Failure(time, None, "run", "interrupted by the user")

    def trajectory(self) -> Trajectory:
        record = jax.tree.map(lambda *a: np.concatenate(a), *[p.record for p in self.pieces])
        return Trajectory(
            ts=np.concatenate([p.ts for p in self.pieces]),
            record=record,
            failure=self.failure,
            num_steps=sum(p.steps for p in self.pieces),
            num_rejected=sum(p.rejected for p in self.pieces),
        )


def drive(
    chunks: Iterable[Callable[[], Piece]],
    t_final: float,
    at_start: Callable[[], Trajectory | None],
    on_progress: Callable[[float], None] | None = None,
) -> Trajectory:
    """Run `chunks` in order (each a call that computes its piece), after `at_start` (a run
    whose initial state already fails returns its trajectory there). Progress is the fraction
    of t_final reached after each chunk; Ctrl-C raises RunInterrupted with the pieces so far
    (None if there is none yet: the program was still being compiled)."""
    log, reached = RunLog(), 0.0
    with interrupts_noted() as interrupted:
        try:
            failed = at_start()
            if failed is not None:
                return failed
            for chunk in chunks:
                piece = chunk()
                if not log.add(piece):
                    break
                reached = piece.reached
                if on_progress is not None:
                    on_progress(min(1.0, reached / t_final))
                if interrupted():
                    raise KeyboardInterrupt
        except KeyboardInterrupt:
            log.interrupted(reached)
            partial = log.trajectory() if log.pieces else None
            raise RunInterrupted(reached, partial) from None
    return log.trajectory()


@contextlib.contextmanager
def interrupts_noted() -> Iterator[Callable[[], bool]]:
    """Yields whether Ctrl-C was pressed since entering. Python raises KeyboardInterrupt
    wherever it happens to be, and inside a callback whose exceptions are ignored (JAX's
    garbage-collection callback, a weakref finalizer) it is lost: here it is also noted, so
    the run stops at the next chunk boundary. In the main thread, chained on the SIGINT
    handler in force (Python's own, or the command line's, which raise), never on one that
    ignores the signal."""
    previous = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is not threading.main_thread() or not callable(previous):
        yield lambda: False
        return
    seen: list[int] = []

    def note(signum, frame):
        seen.append(signum)
        previous(signum, frame)
        raise KeyboardInterrupt  # a handler that returned: Ctrl-C still stops the run

    signal.signal(signal.SIGINT, note)
    try:
        yield lambda: bool(seen)
    finally:
        signal.signal(signal.SIGINT, previous)
