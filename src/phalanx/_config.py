"""JAX configuration phalanx relies on, applied once on import.

float64 everywhere (the paper's gains make the closed loop stiff enough that float32 round-off is
visible in the errors), and a persistent compilation cache so that a second `phalanx run` of a
scenario with the same structure does not pay XLA compilation again.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

# One XLA thread per process: the closed loop is a long chain of small kernels, for which
# intra-op threading only adds synchronisation (sweeps parallelise over processes instead).
XLA_SINGLE_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


def set_process_defaults() -> None:
    """Environment defaults of a phalanx process (the CLI, `python -m phalanx.sweep`, sweep
    workers); effective only before equinox is imported and XLA starts, so entry points call it
    first. A value already set by the user wins.

    EQX_ON_ERROR=nan: equinox's runtime checks inside diffrax otherwise embed host callbacks,
    which keep the compiled program out of JAX's persistent cache; with "nan" they poison the
    result instead, and our own guards report any NaN with robot, quantity and time.
    """
    os.environ.setdefault("XLA_FLAGS", XLA_SINGLE_THREAD)
    os.environ.setdefault("EQX_ON_ERROR", "nan")


def compilation_cache_dir() -> Path:
    """Where compiled XLA programs are kept between processes (override: PHALANX_CACHE_DIR)."""
    root = os.environ.get("PHALANX_CACHE_DIR")
    if root:
        return Path(root)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "phalanx" / "jax"


def enable_compilation_cache() -> None:
    """Turn on JAX's persistent cache (idempotent); silently skipped if the folder is unusable."""
    path = compilation_cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
