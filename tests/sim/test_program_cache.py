"""The traced chunk program kept across processes (sim/_program_cache.py).

A run through a cached (exported, serialized, deserialized) program is bit for bit the run through
`solve_chunk` itself, and a warm one does not trace the closed loop at all; a new structure
misses and still runs; a corrupt file or a program that cannot be exported falls back, never
fails. "A new process" is simulated by emptying the in-process table of loaded programs.
"""

from __future__ import annotations

import types
from pathlib import Path

import jax
import numpy as np
import pytest

from phalanx.scenario._build import build
from phalanx.scenario._load import load_scenario
from phalanx.sim import _program_cache as pc
from phalanx.sim._closed_loop import ClosedLoop
from phalanx.sim._simulate import integrate

T_FINAL = 0.5  # paper-sine over 0.5 s, as tests/sim/test_failures.py: programs are shared

PAIR = """
name = "pair"
sim = { t_final = 0.5 }

[[robots]]
id = 0
pose = [0.0, 0.0, 0.0]

[[robots]]
id = 1
pose = [-3.0, 1.0, "pi/2"]

[leader]
robot = 0
v = [{ kind = "constant", value = 0.5 }]

[formation]
edges = [{ leader = 0, follower = 1, l_d = 2.0, psi_d = "pi/6" }]
"""


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """An empty program cache of this test's own, in a 'new process'."""
    programs = tmp_path / pc.FOLDER
    real = pc.cache_folder

    monkeypatch.setattr(pc, "cache_folder", lambda: None if real() is None else programs)
    monkeypatch.setattr(pc, "_loaded", {})
    monkeypatch.delenv(pc.ENV, raising=False)
    return programs


@pytest.fixture
def counters(monkeypatch):
    """How often a chunk program was exported and how often the closed loop was evaluated in
    Python (traced: `integrate` never evaluates it eagerly on a healthy run)."""
    counts = {"export": 0, "evaluate": 0}
    export, evaluate = jax.export.export, ClosedLoop.evaluate

    def counting_export(fn, *args, **kwargs):
        if getattr(fn, "__name__", "") == "solve_chunk":  # not the start check's program
            counts["export"] += 1
        return export(fn, *args, **kwargs)

    def counting_evaluate(self, *args, **kwargs):
        counts["evaluate"] += 1
        return evaluate(self, *args, **kwargs)

    monkeypatch.setattr(jax.export, "export", counting_export)
    monkeypatch.setattr(ClosedLoop, "evaluate", counting_evaluate)
    return counts


def _built(source="paper-sine", overrides=()):
    return build(load_scenario(source, [f"sim.t_final={T_FINAL}", *overrides]))


def _run(built):
    return integrate(
        built.loop, built.y0, built.t_final, built.sample_rate, built.settings, built.guards
    )


def _uncached(built, monkeypatch):
    with monkeypatch.context() as m:
        m.setenv(pc.ENV, "0")
        return _run(built)


def _assert_identical(a, b):
    assert a.failure == b.failure
    assert (a.num_steps, a.num_rejected) == (b.num_steps, b.num_rejected)
    np.testing.assert_array_equal(a.ts, b.ts)
    leaves_a, leaves_b = jax.tree.leaves(a.record), jax.tree.leaves(b.record)
    assert len(leaves_a) == len(leaves_b)
    for x, y in zip(leaves_a, leaves_b, strict=True):
        assert np.array_equal(x, y, equal_nan=True)  # bit for bit, NaN where NaN


def _new_process():
    pc._loaded.clear()


def test_the_switch_and_the_folder(monkeypatch):
    root = jax.config.jax_compilation_cache_dir  # conftest: the suite's persistent cache
    monkeypatch.delenv(pc.ENV, raising=False)
    assert pc.cache_folder() == Path(root) / pc.FOLDER
    for off in ("0", "false", "off"):
        monkeypatch.setenv(pc.ENV, off)
        assert pc.cache_folder() is None


def test_a_cached_program_runs_bit_identical_without_tracing(folder, counters, monkeypatch):
    built = _built()
    reference = _uncached(built, monkeypatch)

    _new_process()
    first = _run(built)  # a miss: traced once, exported, written
    assert counters["export"] == 1
    assert len(list(folder.glob("solve_chunk-*.jaxexport"))) == 1
    _assert_identical(first, reference)

    _new_process()
    counters["evaluate"] = 0
    warm = _run(built)  # a hit: read, deserialized and called; the closed loop is not traced
    assert counters == {"export": 1, "evaluate": 0}
    _assert_identical(warm, reference)
    assert len(list(folder.glob("guard_violations-*.jaxexport"))) == 1  # the start check too

    # other values, same structure (what a parameter sweep or an edited gain does): a hit too
    changed = _built(overrides=["controller.k1=12", "robots[1].pose=[-2.5, 0.5, 0.1]"])
    _new_process()
    _assert_identical(_run(changed), _uncached(changed, monkeypatch))
    assert counters["export"] == 1
    assert len(list(folder.glob("solve_chunk-*.jaxexport"))) == 1


@pytest.mark.parametrize("damage", [b"not an exported program", b""])
def test_a_corrupt_file_is_ignored_and_rewritten(folder, counters, monkeypatch, damage):
    built = _built()
    reference = _uncached(built, monkeypatch)
    _new_process()
    _run(built)
    (path,) = folder.glob("solve_chunk-*.jaxexport")
    good = path.read_bytes()
    path.write_bytes(damage or good[: len(good) // 2])  # garbage, or a truncated file

    _new_process()
    _assert_identical(_run(built), reference)
    assert counters["export"] == 2  # exported again
    _new_process()
    _assert_identical(_run(built), reference)
    assert counters["export"] == 2  # and rewritten: the next process reads it


def test_a_program_that_cannot_be_exported_runs_uncached(folder, monkeypatch):
    built = _built()
    reference = _uncached(built, monkeypatch)

    def refuse(*args, **kwargs):
        raise ValueError("e.g. a host callback (EQX_ON_ERROR=raise) cannot be exported")

    monkeypatch.setattr(jax.export, "export", refuse)
    _new_process()
    _assert_identical(_run(built), reference)  # what was traced for the export runs
    assert not list(folder.glob("*"))
    assert len(pc._loaded) == 2  # the chunk and the start check: not tried again here


def test_not_used_where_equinox_checks_are_host_callbacks(folder, monkeypatch):
    import phalanx._config as config

    monkeypatch.setattr(config, "equinox_on_error", lambda: "raise")
    _new_process()
    _run(_built())
    assert not pc._loaded
    assert not list(folder.glob("*"))


def test_a_type_without_source_file_is_not_cached():
    cls = types.new_class("NotebookController")
    cls.__module__ = "__not_a_module__"
    assert pc._code_digest((ClosedLoop,)) is not None
    assert pc._code_digest((ClosedLoop, cls)) is None


@pytest.mark.slow  # two more structures to compile, each cached and uncached
def test_a_new_structure_misses_and_still_runs(folder, counters, monkeypatch, tmp_path):
    pair = tmp_path / "pair.toml"
    pair.write_text(PAIR)
    cases = [
        _built(),
        _built(overrides=["controller.kind='kinematic'"]),  # another controller kind
        build(load_scenario(str(pair), [])),  # another number of robots
    ]
    for k, built in enumerate(cases, start=1):
        _new_process()
        run = _run(built)
        assert counters["export"] == k  # each its own program
        assert len(list(folder.glob("solve_chunk-*.jaxexport"))) == k
        _assert_identical(run, _uncached(built, monkeypatch))


def test_lapack_is_started_only_for_a_program_that_calls_it(monkeypatch):
    """Calling an exported program starts jaxlib's LAPACK kernels (importing scipy) only if the
    program has LAPACK calls; both kinds still compute what they should."""
    from jax._src.export import _export

    started = []
    original = _export._ensure_backends_initialized

    def spy(platforms):
        started.append(platforms)
        return original(platforms)

    monkeypatch.setattr(_export, "_ensure_backends_initialized", spy)
    x = jax.numpy.asarray([[2.0, 1.0], [1.0, 3.0]])
    plain = jax.export.export(jax.jit(lambda a: jax.numpy.sin(a) * 2.0))(x)
    solving = jax.export.export(jax.jit(jax.numpy.linalg.inv))(x)
    assert not pc._uses_lapack(plain) and pc._uses_lapack(solving)

    np.testing.assert_allclose(pc._named_call("plain", plain)(x), np.sin(np.asarray(x)) * 2.0)
    assert started == []
    np.testing.assert_allclose(pc._named_call("solving", solving)(x) @ x, np.eye(2), atol=1e-12)
    assert started == [("cpu",)]
    assert _export._ensure_backends_initialized is spy  # put back after the call


FRESH = """
import sys
import jax
jax.config.update("jax_enable_x64", True)
from phalanx.sim import _program_cache as pc
exported = jax.export.deserialize(bytearray(open(sys.argv[1], "rb").read()))
x = jax.numpy.asarray([[2.0, 1.0], [1.0, 3.0]])
value = float(pc._named_call("f", exported)(x)[0, 0])
print(pc._uses_lapack(exported), "scipy" in sys.modules, value)
"""


@pytest.mark.parametrize(("fn", "lapack", "value"), [("inv", True, 0.6), ("sin", False, 0.9093)])
def test_a_new_process_runs_a_stored_program_with_and_without_lapack(tmp_path, fn, lapack, value):
    """A process that never traced: a LAPACK program starts the kernels (without them it
    crashes), a program without LAPACK calls runs without importing scipy."""
    import subprocess
    import sys

    x = jax.numpy.asarray([[2.0, 1.0], [1.0, 3.0]], dtype=jax.numpy.float64)
    f = jax.numpy.linalg.inv if fn == "inv" else jax.numpy.sin
    blob = tmp_path / "program.bin"
    with jax.enable_x64(True):
        blob.write_bytes(bytes(jax.export.export(jax.jit(f))(x).serialize()))
    proc = subprocess.run([sys.executable, "-c", FRESH, str(blob)], capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    uses, scipy_loaded, got = proc.stdout.split()
    assert uses == str(lapack) and scipy_loaded == str(lapack)
    assert abs(float(got) - value) < 1e-3
