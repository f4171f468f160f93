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
from collections.abc import Callable
from pathlib import Path
from typing import ParamSpec, TypeVar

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
