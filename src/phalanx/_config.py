"""How phalanx uses JAX: float64, scoped to phalanx's own calls, and the process defaults of
its commands.

Importing phalanx changes nothing in JAX's global configuration. Every public function that
computes with JAX (`build`, `simulate`, `compare`, `run_sweep`, `replay`) runs inside
`jax.enable_x64(True)`: the paper's gains make the closed loop stiff enough that float32
round-off shows in the errors, so phalanx computes in float64 whatever the process's own
setting is. Lower-level JAX code of a user's own on phalanx objects (`jax.grad` through
`phalanx.solve_chunk`) must run with float64 on, inside `with jax.enable_x64(True):` or after
`jax.config.update("jax_enable_x64", True)`; `solve_chunk` refuses to run in float32.

The `phalanx` command (a process of its own) also sets, before JAX starts, one XLA thread per
process and equinox's runtime errors as NaN (`set_process_defaults`), and keeps compiled
programs in a persistent cache (`enable_compilation_cache`).
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn, ParamSpec, TypeVar

from ._errors import PhalanxError

# One XLA thread per process: the closed loop is a long chain of small kernels, for which
# intra-op threading only adds synchronisation (sweeps parallelise over processes instead).
XLA_SINGLE_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"

P = ParamSpec("P")
R = TypeVar("R")


def float64(fn: Callable[P, R]) -> Callable[P, R]:
    """Run `fn` with JAX in float64, scoped to the call (the process's setting is untouched)."""

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        import jax

        with jax.enable_x64(True):
            return fn(*args, **kwargs)

    return wrapper


def require_float64(what: str) -> None:
    """Refuse to trace phalanx's engine in float32 (it would silently truncate every state)."""
    import jax

    # jax.config's flags are attributes it sets at runtime, unknown to its type information
    if not jax.config.jax_enable_x64:  # type: ignore[attr-defined]
        raise PhalanxError(
            f"{what} computes in float64, and JAX is in float32 here: call it inside "
            "`with jax.enable_x64(True):` or after jax.config.update('jax_enable_x64', True)"
        )


def set_process_defaults() -> None:
    """Environment defaults of a phalanx process (the CLI, `python -m phalanx.sweep`, sweep
    workers); effective only before equinox is imported and XLA starts, so entry points call it
    first. A value already set by the user wins.

    EQX_ON_ERROR=nan: equinox's runtime checks inside diffrax otherwise embed host callbacks,
    which keep the compiled program out of JAX's persistent cache; with "nan" they poison the
    result instead, and our own guards report any NaN with robot, quantity and time.
    JAX_ENABLE_X64=1: the command's own process is float64 throughout.
    """
    os.environ.setdefault("XLA_FLAGS", XLA_SINGLE_THREAD)
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    os.environ.setdefault("JAX_ENABLE_X64", "1")


class _DeferredDask:
    """xarray's record of dask as a duck-array library (its `DuckArrayModule("dask")`),
    resolved only once dask.array is imported: until then no dask array can exist, so its array
    type is the empty tuple; anything else asked of it imports dask, as xarray would have."""

    def __init__(self, factory: Callable[[str], object], cache: dict) -> None:
        self._factory, self._cache = factory, cache

    def _real(self) -> object:
        real = self._factory("dask")
        self._cache["dask"] = real
        return real

    @property
    def type(self) -> tuple:
        if "dask.array" not in sys.modules:
            return ()
        return self._real().type  # type: ignore[attr-defined]

    def __getattr__(self, name: str):
        return getattr(self._real(), name)


def _unless_dask(fn: Callable, default: object) -> Callable:
    """`fn`, answering `default` while dask is not imported (no dask object exists then)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if "dask" not in sys.modules:
            return default
        return fn(*args, **kwargs)

    wrapper.__phalanx_deferred__ = True  # type: ignore[attr-defined]
    return wrapper


def defer_dask_in_xarray() -> None:
    """Keep xarray from importing dask (and with it scipy, distributed and the rest, about a
    second) in a process that uses no dask: with dask installed, xarray imports dask.array the
    first time it builds a variable (to check whether the data is a dask array) and
    dask.distributed when it writes a NetCDF file (to choose a lock for a dask scheduler).
    Both questions have the answer "no dask" while dask is not imported, so here they are
    answered without importing it, and as before once anything imports dask. Idempotent; does
    nothing if dask is already imported or this xarray does not have these internals."""
    if "dask" in sys.modules:
        return
    try:
        from xarray.backends import locks, writers
        from xarray.core import utils as core_utils
        from xarray.namedarray import pycompat
        from xarray.namedarray import utils as named_utils
    except ImportError:
        return
    cache = getattr(pycompat, "_cached_duck_array_modules", None)
    factory = getattr(pycompat, "DuckArrayModule", None)
    if isinstance(cache, dict) and factory is not None and "dask" not in cache:
        cache["dask"] = _DeferredDask(factory, cache)
    for module, name, default in (
        (named_utils, "is_dask_collection", False),
        (core_utils, "is_dask_collection", False),
        (locks, "get_dask_scheduler", None),
        (writers, "get_dask_scheduler", None),
    ):
        fn = getattr(module, name, None)
        if callable(fn) and not getattr(fn, "__phalanx_deferred__", False):
            setattr(module, name, _unless_dask(fn, default))


def equinox_on_error() -> str:
    """equinox's runtime-error mode in this process: what it read from EQX_ON_ERROR when it
    was imported (the environment's value if it is not imported yet)."""
    config = sys.modules.get("equinox._config")
    value = getattr(config, "EQX_ON_ERROR", None)
    return str(value) if value is not None else os.environ.get("EQX_ON_ERROR", "raise")


def exit_process(code: int | str | None = 0) -> NoReturn:
    """End a command's process now, as `sys.exit(code)` would, without Python's finalization.

    After a run, tearing the interpreter down (freeing every module, JAX's compiled programs
    and the XLA runtime one object at a time) takes a second or more; the operating system
    reclaims all of it at once. The exit handlers still run (they flush logs, wait for JAX's
    pending effects), then the standard streams are flushed and the process ends with `code`
    (None is 0; anything but an int is printed to stderr and gives 1, as with sys.exit)."""
    import atexit

    if code is None:
        status = 0
    elif isinstance(code, int):
        status = code
    else:
        print(code, file=sys.stderr)
        status = 1
    # JAX's own exit handler tears the XLA runtime down (clear_backends). Under a computation
    # still in flight, as when Ctrl-C interrupts a run's first chunk, that crashed the process
    # (SIGSEGV) after its last line; the operating system reclaims the runtime anyway.
    clean_up = getattr(sys.modules.get("jax._src.api"), "clean_up", None)
    if clean_up is not None:
        atexit.unregister(clean_up)
    try:
        atexit._run_exitfuncs()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # a closed or broken pipe: nothing left to say
                pass
        os._exit(status)


def compilation_cache_dir() -> Path:
    """Where compiled XLA programs are kept between processes (override: PHALANX_CACHE_DIR)."""
    root = os.environ.get("PHALANX_CACHE_DIR")
    if root:
        return Path(root)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "phalanx" / "jax"


def enable_compilation_cache() -> None:
    """Turn on JAX's persistent compilation cache in `compilation_cache_dir()`, so that a later
    process that runs a scenario of the same structure does not compile it again (idempotent;
    silently skipped if the folder is unusable). This sets JAX's global cache options."""
    import jax

    path = compilation_cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
