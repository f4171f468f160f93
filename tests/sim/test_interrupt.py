"""Ctrl-C during a run raises KeyboardInterrupt (RunInterrupted), whenever it comes: while the
program is traced or compiled (no chunk done: it used to end in a TypeError), between chunks
(carrying the completed chunks' samples), or inside a callback that swallows it."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

import phalanx as px
from phalanx._errors import RunInterrupted
from phalanx.sim import _simulate

pytestmark = pytest.mark.timeout(600)

SETS = ["sim.t_final=8.5", "controller.rbf.levels=[0.0]"]


@pytest.fixture(scope="module")
def built():
    return px.build(px.load_scenario("paper-sine", set=SETS))


def test_interrupt_before_any_chunk_is_a_keyboard_interrupt(built, monkeypatch):
    def compiling(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(_simulate, "call_cached", compiling)
    with pytest.raises(KeyboardInterrupt) as info:
        px.simulate(built)
    assert isinstance(info.value, RunInterrupted)
    assert info.value.trajectory is None and info.value.time == 0.0


def test_interrupt_between_chunks_keeps_the_completed_chunks(built):
    def progress(fraction):
        raise KeyboardInterrupt

    with pytest.raises(RunInterrupted) as info:
        px.simulate(built, progress=progress)
    traj = info.value.trajectory
    assert info.value.time == 4.0 and traj.failure.reason == "interrupted by the user"
    assert np.all(traj.ts <= 4.0) and len(traj.ts) == 400


@pytest.fixture
def python_handles_ctrl_c():
    """Python's own SIGINT handler for the test, whatever this process inherited: started in
    the background of a shell without job control, it has SIGINT ignored, and a run then
    rightly notes nothing (interrupts_noted chains on no handler that ignores the signal)."""
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, inherited)


def test_a_swallowed_interrupt_still_stops_the_run(built, python_handles_ctrl_c):
    """SIGINT inside code that ignores exceptions (as JAX's gc callback does) is noted: the run
    stops at the next chunk boundary."""
    calls = []

    def progress(fraction):
        calls.append(fraction)
        if len(calls) == 1:
            try:
                os.kill(os.getpid(), signal.SIGINT)
                signal.sigtimedwait([], 0.05) if hasattr(signal, "sigtimedwait") else None
                for _ in range(1000):  # the handler runs between bytecodes
                    pass
            except KeyboardInterrupt:
                pass  # swallowed

    with pytest.raises(RunInterrupted) as info:
        px.simulate(built, progress=progress)
    assert len(calls) == 1 and info.value.time == 4.0
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
