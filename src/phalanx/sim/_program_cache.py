"""The traced chunk program kept across processes (jax.export), so a warm run does not trace.

JAX's persistent compilation cache keeps the compiled XLA program, but it is looked up by the
StableHLO that tracing produces: every new process still traces the whole closed loop (Python,
seconds) before it can find the compiled program. Here the traced program itself is kept: the
first run of a structure exports `solve_chunk` as a function of the flat array leaves of its
arguments (`jax.export`), writes the serialized StableHLO next to the compilation cache, and
every later process deserializes it and calls it, so no Python tracing of the closed loop
happens; its XLA compile then hits the persistent compilation cache.

- Key: everything the traced program depends on besides the array values: the pytree structure
  of (loop, state, times, settings, guards) with the types' modules, every leaf's shape, dtype
  and weak type, the static (non-array) leaves, the contents of phalanx's engine source files
  (all but cli/, io/, analysis/, sweep/) and of any other module that defines a type in the
  loop (a plug-in controller), the versions of jax, jaxlib, diffrax, equinox, lineax,
  optimistix and numpy, float64 on/off, EQX_ON_ERROR and the backend. Runs that differ only in
  values (gains, masses, initial poses, attack amplitudes, guard limits) share one program, as
  they share one compiled program. A structure with a class that has no source file (defined
  in a notebook) or a static value known only by its address is not cached.
- Active only when JAX's persistent compilation cache is on (`phalanx.enable_compilation_cache`,
  which the command calls, or the user's own `jax_compilation_cache_dir`); the programs go in
  its `phalanx-programs/` folder. `PHALANX_PROGRAM_CACHE=0` turns it off (debugging).
- Used only by the forward integration (`integrate`); `solve_chunk` itself stays the plain
  `eqx.filter_jit` function, differentiable and traceable. A run through the exported program
  is bit for bit the run through `solve_chunk` (tests/sim/test_program_cache.py): the same
  StableHLO is compiled by the same XLA.
- Never a failure of its own: with EQX_ON_ERROR=raise or breakpoint (equinox's checks are host
  callbacks, which jax.export refuses) it is not used; a program that cannot be exported runs
  as traced, without being kept; a file that cannot be read or does not deserialize is
  ignored and rewritten; a cached program that cannot be called falls back to `solve_chunk`.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib
import os
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import numpy as np

from ..control._base import ControllerSignals
from ._closed_loop import Record

ENV = "PHALANX_PROGRAM_CACHE"
FOLDER = "phalanx-programs"
FORMAT = 1  # bump when the file layout or the exported function's signature changes
_OFF = {"0", "false", "no", "off"}
_DEPENDENCIES = ("jax", "jaxlib", "diffrax", "equinox", "lineax", "optimistix", "numpy")
# phalanx's parts that no traced program runs (results, reports, commands, sweeps): an edit
# there does not invalidate the programs
_NOT_TRACED = ("cli", "io", "analysis", "sweep", "plots.py", "_progress.py", "__main__.py")


def cache_folder() -> Path | None:
    """Where exported programs are kept (None: the program cache is off)."""
    if os.environ.get(ENV, "1").strip().lower() in _OFF:
        return None
    root = jax.config.jax_compilation_cache_dir  # type: ignore[attr-defined]
    if not root or "://" in str(root):  # off, or a remote store we do not write to
        return None
    return Path(root) / FOLDER


# ------------------------------------------------------------------------------------ the key
def _files_digest(files: list[Path], root: Path | None) -> str:
    h = hashlib.sha256()
    for f in files:
        h.update(str(f.relative_to(root) if root else f).encode())
        try:
            h.update(f.read_bytes() if f.suffix == ".py" else repr(f.stat()[6:]).encode())
        except OSError:
            h.update(b"unreadable")
    return h.hexdigest()


@functools.cache
def _digest_of(stamp: tuple) -> str:
    root, entries = stamp
    return _files_digest([Path(p) for p, *_ in entries], Path(root) if root else None)


def _stamp(files: list[Path], root: Path | None) -> tuple:
    """(root, ((path, mtime, size), ...)): a digest is recomputed only when a file changes."""
    entries = []
    for f in files:
        try:
            st = f.stat()
            entries.append((str(f), st.st_mtime_ns, st.st_size))
        except OSError:
            entries.append((str(f), 0, 0))
    return (str(root) if root else "", tuple(entries))


def _package_digest() -> str:
    package = Path(__file__).resolve().parents[1]
    files = [
        f
        for f in sorted(package.rglob("*.py"))
        if f.relative_to(package).parts[0] not in _NOT_TRACED
    ]
    return _digest_of(_stamp(files, package))


@functools.cache
def _environment() -> str:
    versions = []
    for name in _DEPENDENCIES:
        module = sys.modules.get(name) or importlib.import_module(name)
        versions.append(f"{name}={getattr(module, '__version__', '?')}")
    from .. import __version__

    return ";".join([f"phalanx={__version__}", *versions, f"format={FORMAT}"])


def _node_types(tree) -> tuple[type, ...]:
    """Every type in `tree`, nodes and leaves (a leaf that is a class counts as one)."""
    types: set[type] = set()

    def visit(node) -> bool:
        types.add(node if isinstance(node, type) else type(node))
        return False

    jax.tree_util.tree_flatten(tree, is_leaf=visit)
    return tuple(sorted(types, key=lambda t: (t.__module__, t.__qualname__, id(t))))


def _code_digest(types: tuple[type, ...]) -> str | None:
    """The source of phalanx and of every other module that defines one of `types` (a plug-in);
    None if a type's code is not in a file (a class defined in a notebook or a session)."""
    package = Path(__file__).resolve().parents[1]
    parts = [_package_digest()]
    skip = set(sys.stdlib_module_names) | set(_DEPENDENCIES) | {"builtins"}
    for t in types:
        parts.append(f"{t.__module__}.{t.__qualname__}")
        if t.__module__.split(".")[0] in skip:
            continue  # the versions cover it
        file = getattr(sys.modules.get(t.__module__), "__file__", None)
        if not file:
            return None
        path = Path(file).resolve()
        if not path.is_relative_to(package):
            parts.append(_digest_of(_stamp([path], None)))
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def _aval(x) -> str:
    a = jax.typeof(x)
    return f"{a.dtype}{list(a.shape)}{'w' if getattr(a, 'weak_type', False) else ''}"


def program_key(name: str, structure: str, code: str) -> str:
    """The file key of a program: its name, the structure of its arguments, the code it runs,
    and the software and settings that trace it."""
    from .._config import equinox_on_error

    text = "\n".join(
        [
            name,
            _environment(),
            f"x64={bool(jax.config.jax_enable_x64)}",  # type: ignore[attr-defined]
            f"EQX_ON_ERROR={equinox_on_error()}",
            f"backend={jax.default_backend()}",
            structure,
            code,
        ]
    )
    return hashlib.sha256(text.encode()).hexdigest()[:32]


# ---------------------------------------------------------------------------- the programs
@functools.cache
def _register_output_types() -> None:
    """Let jax.export serialize the output's named tuples (their structure comes back with the
    program, so a cached program needs no tracing to rebuild its outputs)."""
    for cls in (Record, ControllerSignals):
        try:
            jax.export.register_namedtuple_serialization(
                cls, serialized_name=f"phalanx.{cls.__name__}"
            )
        except ValueError:  # already registered in this process
            pass


class _Program:
    """A chunk program on flat leaves; `state_treedef` rebuilds the final state."""

    def __init__(self, call: Callable, state_treedef) -> None:
        self.call = call
        self.state_treedef = state_treedef


# this process's programs (None: not cacheable), by name, folder, types and structure
_loaded: dict[tuple, _Program | None] = {}


def _flat_function(name: str, fn: Callable, treedef, static, whole: bool) -> Callable:
    """`fn` as a function of the flat array leaves of its arguments, named `name`; its output
    as it is (`whole`) or, for a chunk solver, with the final state flattened."""

    def flat(*leaves):
        args = eqx.combine(jax.tree.unflatten(treedef, leaves), static)
        out = fn(*args)
        if whole:
            return out
        return (out.record, tuple(jax.tree.leaves(out.final)), *out[2:])

    flat.__name__ = flat.__qualname__ = name
    return flat


def _named_call(name: str, exported: Any) -> Callable:
    """The exported program, jit-compiled under `name` (XLA's cache files are named after it:
    jit_solve_chunk-..., as for the traced function)."""
    lapack = _uses_lapack(exported)

    def call(*leaves):
        return exported.call(*leaves)

    call.__name__ = call.__qualname__ = name
    compiled = jax.jit(call)

    def run(*leaves):
        with _lapack_started_only_if(lapack):
            return compiled(*leaves)

    return run


def _uses_lapack(exported: Any) -> bool:
    """Whether the program calls a kernel that starting jaxlib's LAPACK makes available: the
    custom-call target names jaxlib registers (lapack_dgetrf_ffi, ...) are plain strings in the
    serialized module (printing the module as text to look for them takes 0.2 s). A program
    that calls one without the start crashes the process, so anything unknown counts as yes."""
    try:
        from jax._src.lib import lapack

        targets = [name.encode() for name in lapack._lapack.registrations()]
        blob = bytes(exported.mlir_module_serialized)
    except Exception:  # not knowable: as if it did
        return True
    return not targets or any(name in blob for name in targets)


@contextlib.contextmanager
def _lapack_started_only_if(needed: bool) -> Iterator[None]:
    """Lowering a call of an exported program starts jaxlib's CPU LAPACK kernels whatever the
    program, which imports scipy.linalg (0.2 s of a warm run's start; tests/sim/
    test_program_cache.py). For a program without LAPACK calls that start is skipped: a
    traced program that needs the kernels later starts them through its own lowering."""
    module = sys.modules.get("jax._src.export._export")
    original = getattr(module, "_ensure_backends_initialized", None)
    if needed or original is None:
        yield
        return
    module._ensure_backends_initialized = lambda platforms: None  # type: ignore[union-attr]
    try:
        yield
    finally:
        module._ensure_backends_initialized = original  # type: ignore[union-attr]


def _read(path: Path, leaves: list) -> Any:
    """The exported program in `path`, or None if missing, unreadable or not this program."""
    try:
        blob = path.read_bytes()
    except OSError:
        return None
    try:
        exported = jax.export.deserialize(bytearray(blob))
        want = [(tuple(np.shape(x)), np.dtype(jax.typeof(x).dtype)) for x in leaves]
        have = [(tuple(a.shape), np.dtype(a.dtype)) for a in exported.in_avals]
        return exported if want == have else None
    except Exception:  # a corrupt or foreign file: ignored, and rewritten below
        return None


def _write(path: Path, blob: bytes) -> None:
    """Atomically (a reader never sees half a file); silently skipped if the folder is unusable."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)
    except OSError:
        pass


def _program(
    name: str, fn: Callable, args: tuple, leaves: list, treedef, static, whole: bool = False
) -> _Program | None:
    from .._config import equinox_on_error

    folder = cache_folder()
    if folder is None or equinox_on_error() in ("raise", "breakpoint"):
        return None  # off; or equinox's checks are host callbacks, which jax.export refuses
    types = _node_types(args)
    static_leaves = jax.tree.leaves(static)
    structure = "\n".join([str(treedef), repr(static_leaves), ",".join(map(_aval, leaves))])
    # this process's programs are told apart by the identity of their types, as jit does
    memo = (name, folder, types, structure)
    if memo in _loaded:
        return _loaded[memo]
    code = _code_digest(types)
    if code is None or " at 0x" in structure:  # code or a static value not known by content
        _loaded[memo] = None
        return None
    path = folder / f"{name}-{program_key(name, structure, code)}.jaxexport"
    _register_output_types()
    exported = _read(path, leaves)
    state_treedef = None if whole else jax.tree.structure(args[1])
    if exported is None:
        traced = jax.jit(_flat_function(name, fn, treedef, static, whole))
        try:
            exported = jax.export.export(traced)(*leaves)
            blob = exported.serialize()
        except Exception:  # not exportable (a host callback, an output jax.export cannot
            # serialize, no flatbuffers): run what was just traced, without keeping it
            _loaded[memo] = _Program(traced, state_treedef)
            return _loaded[memo]
        _write(path, bytes(blob))
    program = _Program(_named_call(name, exported), state_treedef)
    _loaded[memo] = program
    return program


def _forget(program: _Program) -> None:
    """A program that cannot be called is not tried again in this process."""
    for key, value in list(_loaded.items()):
        if value is program:
            _loaded[key] = None


def call_cached(name: str, fn: Callable, *args):
    """`fn(*args)` for a chunk solver `fn(loop, y, t0, t1, ts, settings, guards) -> ChunkOutput`,
    through the exported program of its structure where the program cache is on; `fn` itself
    otherwise, and whenever the cached program cannot be used."""
    from ._simulate import ChunkOutput  # (here: _simulate imports this module)

    dynamic, static = eqx.partition(args, eqx.is_array)
    leaves, treedef = jax.tree.flatten(dynamic)
    program = _program(name, fn, args, leaves, treedef, static)
    if program is None:
        return fn(*args)
    try:
        record, final, *rest = program.call(*leaves)
    except Exception:  # e.g. a jax that cannot call this calling convention: trace instead
        _forget(program)
        return fn(*args)
    return ChunkOutput(record, jax.tree.unflatten(program.state_treedef, final), *rest)


def call_stored(name: str, fn: Callable, jitted: Callable, *args):
    """`fn(*args)` for a function whose output jax.export serializes as it is (dicts, tuples
    and lists of arrays), through its stored program where the program cache is on, so that
    a warm process does not trace it; `jitted(*args)` (fn compiled) otherwise, and whenever
    the stored program cannot be used."""
    dynamic, static = eqx.partition(args, eqx.is_array)
    leaves, treedef = jax.tree.flatten(dynamic)
    program = _program(name, fn, args, leaves, treedef, static, whole=True)
    if program is None:
        return jitted(*args)
    try:
        return program.call(*leaves)
    except Exception:  # as in call_cached: trace instead
        _forget(program)
        return jitted(*args)
