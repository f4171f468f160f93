"""Ctrl-C, SIGTERM and SIGHUP as one kind of interrupt, and the short stretches they wait for.

The command line makes SIGTERM and SIGHUP interrupt the way Ctrl-C does (a KeyboardInterrupt,
through the SIGINT handler in force, so that the simulator's own Ctrl-C handling keeps the
samples of the finished chunks whichever signal came) and remembers which signal it was: the
command then keeps what is complete, marks what is not, and exits with 128 + the signal
number (130, 143, 129). `deferred()` holds a signal back while an output folder switches from
one run to the next (a few renames), so only SIGKILL or a crash can stop it half way, and the
folder's manifest then says so.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.abc
import importlib.machinery
import signal
import sys
import threading
import types
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any

SIGNALS = tuple(
    getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name)
)


class Interrupted(KeyboardInterrupt):
    """The user (SIGINT) or the system (SIGTERM, SIGHUP) stopped the program; `note` says
    what was kept where, if the code that stopped knows."""

    def __init__(self, signum: int = signal.SIGINT, note: str = "") -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.note = note


class _State:
    """Which signal arrived (None: none), whether one must wait (depth of `deferred`), and the
    swallowed ones on their way again (`_redeliver`)."""

    def __init__(self) -> None:
        self.received: int | None = None
        self.pending: int | None = None
        self.depth = 0
        self.redeliveries: list[threading.Timer] = []


_state = _State()  # signals are process-wide: so is what they did


def received() -> int | None:
    """The signal (SIGINT, SIGTERM or SIGHUP) that interrupted the current command, None if
    none did."""
    return _state.received


def _handler(signum: int, frame: FrameType | None) -> None:
    """SIGTERM and SIGHUP (and any signal while deferred): noted, then raised as Ctrl-C is,
    through the SIGINT handler in force (the simulator installs one that also notes it, to stop
    at the next chunk even where an exception would be lost inside a callback)."""
    _state.received = signum
    if _state.depth > 0:
        _state.pending = signum
        return
    on_sigint = signal.getsignal(signal.SIGINT)
    if callable(on_sigint) and on_sigint is not _handler:
        on_sigint(signum, frame)  # raises KeyboardInterrupt (Python's, or the simulator's)
    raise Interrupted(signum)


def _note_sigint(signum: int, frame: FrameType | None) -> None:
    """Ctrl-C as Python's own handler takes it (a KeyboardInterrupt), and noted."""
    _state.received = signum
    signal.default_int_handler(signum, frame)


REDELIVERY_DELAY = 0.05  # s: long enough for the callback that swallowed the interrupt to end


def _redeliver(report: Callable[[Any], object], unraisable: Any) -> None:
    """`sys.unraisablehook`: a KeyboardInterrupt raised inside a callback whose exceptions
    Python ignores (JAX's garbage-collection callback runs often while JAX loads and traces) is
    lost, and the command would carry on to its end; instead the signal that raised it is sent
    again a moment later, from a timer thread, so that it interrupts wherever the main thread
    is then (again, if that is another such callback). Everything else is reported as before."""
    if not isinstance(unraisable.exc_value, KeyboardInterrupt):
        report(unraisable)
        return
    signum = getattr(unraisable.exc_value, "signum", None) or _state.received or signal.SIGINT
    timer = threading.Timer(REDELIVERY_DELAY, signal.raise_signal, args=(signum,))
    timer.daemon = True
    _state.redeliveries.append(timer)
    timer.start()


@contextlib.contextmanager
def signals_as_interrupts() -> Iterator[None]:
    """Within the block SIGTERM and SIGHUP interrupt as Ctrl-C does (a KeyboardInterrupt),
    and `received()` says which came; SIGINT raises as Python's own handler does and is noted,
    and the code inside (the simulator) may chain a handler of its own on it. A signal whose
    KeyboardInterrupt Python swallowed in a callback is sent again (`_redeliver`), without
    Python's "Exception ignored" report; one still on its way when the block ends is cancelled
    (`received()` still says it came). Outside the main thread, where
    Python cannot install handlers, nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    others = [s for s in SIGNALS if s != signal.SIGINT]
    previous = {s: signal.getsignal(s) for s in SIGNALS}
    _state.received = _state.pending = None
    _state.depth = 0
    signal.signal(signal.SIGINT, _note_sigint)
    for s in others:
        signal.signal(s, _handler)
    report_unraisable = sys.unraisablehook
    sys.unraisablehook = functools.partial(_redeliver, report_unraisable)
    try:
        yield
    finally:
        for timer in _state.redeliveries:  # with the handlers still in force: one that fired
            timer.cancel()  # raises here, and the command ends as interrupted
            timer.join()
        _state.redeliveries.clear()
        sys.unraisablehook = report_unraisable
        for s, h in previous.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Hold SIGINT, SIGTERM and SIGHUP until the block ends, then deliver the first that came
    to the handler in force before it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in SIGNALS}
    for s in SIGNALS:
        signal.signal(s, _handler)
    _state.depth += 1
    try:
        yield
    finally:
        _state.depth -= 1
        pending, _state.pending = _state.pending, None
        for s, h in previous.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
        if pending is not None:
            signal.raise_signal(pending)


class _HeldWhileLoading(importlib.machinery.ExtensionFileLoader):
    """A C extension's loader that holds the signals (`deferred`) from the start of its
    module's creation to the end of its execution: an interrupt raised in either, or between
    the two (the module created, not yet registered), crashes jaxlib's extension (SIGSEGV)."""

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType:
        self._held = contextlib.ExitStack()
        self._held.enter_context(deferred())
        try:
            return super().create_module(spec)
        except BaseException:
            self._held.close()
            raise

    def exec_module(self, module: types.ModuleType) -> None:
        with self._held:
            super().exec_module(module)


class _ExtensionsLoadWhole(importlib.abc.MetaPathFinder):
    """Finds what the other finders find, and has C extensions initialise whole: a Ctrl-C that
    lands inside jaxlib's extension while it starts crashes the process (SIGSEGV) or fails its
    import ("Encountered an error while initializing the extension")."""

    def find_spec(self, name: str, path: Any, target: Any = None) -> Any:
        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(name, path, target)
            if spec is None:
                continue
            if type(spec.loader) is importlib.machinery.ExtensionFileLoader:
                spec.loader = _HeldWhileLoading(spec.loader.name, spec.loader.path)
            return spec
        return None


def extensions_load_whole() -> None:
    """From now on a signal that comes while a C extension module initialises waits until it
    has (a fraction of a second), then interrupts as usual (the command line's first step)."""
    if not any(isinstance(f, _ExtensionsLoadWhole) for f in sys.meta_path):
        sys.meta_path.insert(0, _ExtensionsLoadWhole())


INTERRUPTED_REASON = "interrupted by the user"  # the simulator's failure reason (sim/)


def stopped_by_signal(ds: object) -> bool:
    """Whether a result (a Dataset) ends early because its run was interrupted (Ctrl-C, or a
    signal the CLI turned into one), not because of a guard or the solver."""
    attrs = getattr(ds, "attrs", {})
    return attrs.get("status") == "failed" and INTERRUPTED_REASON in str(attrs.get("failure"))
