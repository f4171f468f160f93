"""The fixed cost of a warm `phalanx run`: end to end, per phase, and against the run's own solve.

    python benchmarks/bench_startup.py [--scenario paper-sine] [--repeats 5] [--cache-dir DIR]

Everything runs in subprocesses, as a user's command does. First `phalanx run SCENARIO
--no-figures --quiet --out TMP` twice, so that JAX's persistent compilation cache (and phalanx's
program cache, sim/_program_cache.py) hold what the run needs; then, `--repeats` times each:

- end to end: the real console script, wall and CPU (user + sys) time of the process;
- the phases: a child process that imports the modules the command imports (the list is read from
  one run of the command under `python -X importtime`), then runs the same command in-process
  (`phalanx.cli.main`) with the library's entry points wrapped in timers (load + validate, build,
  integrate, to_dataset, save), JAX's own compile events attributed to the phase they fall in
  (trace = Python tracing to a jaxpr, lower = jaxpr to StableHLO, compile = the XLA compile or
  the persistent-cache load), and then integrates the same built scenario again in the same
  process: that second solve is the run's *own in-process solve*;
- references: `python -c pass` (the interpreter) and `python -c "import jax, diffrax, equinox"`
  (a floor no phalanx change can go below).

The headline is overhead = median end-to-end wall - median in-process solve, against the 2 s
target of issue 11, and phalanx's own part = overhead - the import floor of jax, diffrax,
equinox and xarray, against the 2 s target of issue 26. The machine may be shared: every number
is a median of `--repeats` processes, CPU seconds are printed next to wall seconds (contention
inflates wall time more), and the references are measured in the same run so that ratios
compare across runs.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET = 2.0  # [s] issue 11: warm run at most 2 s more than its own in-process solve
OWN_TARGET = 2.0  # [s] issue 26: phalanx's own part, the overhead above the import floor
FLOOR = "import jax, diffrax, equinox, xarray; jax.numpy.zeros(1)"  # issue 26's import floor
_CHILD = "--child"


# --- the child: one instrumented run ----------------------------------------------------------


def _union(spans: list[tuple[float, float]]) -> float:
    """Total length of a union of intervals (nested jit traces are counted once)."""
    total, end = 0.0, -float("inf")
    for a, b in sorted(spans):
        if b <= end:
            continue
        total += b - max(a, end)
        end = b
    return total


def _child(spec: dict) -> None:
    """Import the command's modules, run the command in-process with timers, solve again."""
    t_enter = time.time()
    phases: dict[str, float] = {"interpreter start": t_enter - spec["spawned"]}
    t0 = time.perf_counter()
    from phalanx._config import set_process_defaults

    set_process_defaults()  # what the command does before anything imports equinox
    failed = []
    for name in spec["modules"]:
        try:
            __import__(name)
        except Exception:  # a module only importable in its own context; the run imports it
            failed.append(name)
    phases["imports"] = time.perf_counter() - t0

    import jax
    from jax import monitoring

    events = {
        "/jax/core/compile/jaxpr_trace_duration": "trace",
        "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
        "/jax/core/compile/backend_compile_duration": "compile",
    }
    spans: list[tuple[str, float, float]] = []
    counts: dict[str, int] = {}

    def on_span(event: str, start: float, end: float, **kw) -> None:
        if event in events:
            spans.append((events[event], start, end))

    def on_event(event: str, **kw) -> None:
        counts[event] = counts.get(event, 0) + 1

    monitoring.register_event_time_span_listener(on_span)
    monitoring.register_event_listener(on_event)

    import phalanx
    import phalanx._simulation as simulation
    from phalanx.cli import main

    windows: list[tuple[str, float, float]] = []  # (phase, start, end) in time.time()

    def timed(phase: str, fn):
        def wrapper(*args, **kwargs):
            a = time.time()
            try:
                return fn(*args, **kwargs)
            finally:
                windows.append((phase, a, time.time()))

        return wrapper

    captured: dict = {}

    def keep_built(fn):
        def wrapper(*args, **kwargs):
            built = fn(*args, **kwargs)
            captured["built"] = built
            return built

        return wrapper

    phalanx.load_scenario = timed("load + validate", phalanx.load_scenario)
    phalanx.build = keep_built(timed("build", phalanx.build))
    phalanx.save = timed("save NetCDF", phalanx.save)
    phalanx.metrics = timed("metrics", phalanx.metrics)
    phalanx.enable_compilation_cache = timed("cache setup", phalanx.enable_compilation_cache)
    simulation.integrate = timed("integrate", simulation.integrate)
    simulation.to_dataset = timed("to_dataset", simulation.to_dataset)

    import phalanx._config as config

    def keep_running(code=0):  # the command's main() may end the process itself
        raise SystemExit(code)

    exit_process = getattr(config, "exit_process", None)
    if exit_process is not None:
        config.exit_process = keep_running
    sys.argv = ["phalanx", "run", spec["scenario"], "--no-figures", "--quiet", "--out", spec["out"]]
    saved_stdout, sys.stdout = sys.stdout, open(os.devnull, "w")  # the command's tables
    a = time.time()
    try:
        main()
    except SystemExit as exc:
        if exc.code not in (None, 0):
            raise
    finally:
        sys.stdout = saved_stdout
        if exit_process is not None:
            config.exit_process = exit_process
    command = time.time() - a

    for phase, start, end in windows:
        phases[phase] = phases.get(phase, 0.0) + end - start
    in_windows = sum(end - start for _, start, end in windows)
    phases["other (CLI, tables, files)"] = command - in_windows

    # JAX's compile events, by the phase whose window holds them
    jax_by_phase: dict[str, dict[str, float]] = {}
    for phase, start, end in windows:
        for kind in ("trace", "lower", "compile"):
            inside = [(s, e) for k, s, e in spans if k == kind and s >= start and e <= end]
            if inside:
                jax_by_phase.setdefault(phase, {})[kind] = _union(inside)

    from phalanx.sim._simulate import integrate

    built = captured["built"]
    solves = []
    with jax.enable_x64(True):
        for _ in range(spec["solves"]):
            a = time.perf_counter()
            integrate(
                built.loop,
                built.y0,
                built.t_final,
                built.sample_rate,
                built.settings,
                built.guards,
            )
            solves.append(time.perf_counter() - a)
    result = {
        "phases": phases,
        "jax": jax_by_phase,
        "solve": min(solves),
        "solves": solves,
        "cache_requests": counts.get("/jax/compilation_cache/compile_requests_use_cache", 0),
        "cache_hits": counts.get("/jax/compilation_cache/cache_hits", 0),
        "failed_imports": failed,
        "heavy": sorted(
            m
            for m in ("dask", "distributed", "zarr", "matplotlib", "scipy", "pandas", "xarray")
            if m in sys.modules
        ),
    }
    result["printed"] = time.time()  # the parent takes exit time from here
    print(json.dumps(result), flush=True)
    # end as the command ends: through _config.exit_process where its main() uses it
    import inspect

    import phalanx.cli._commands as commands

    if exit_process is not None and "exit_process" in inspect.getsource(commands.main):
        exit_process(0)


# --- the parent -------------------------------------------------------------------------------


def _phalanx() -> str:
    exe = shutil.which("phalanx", path=str(Path(sys.executable).parent)) or shutil.which("phalanx")
    if exe is None:
        sys.exit("the `phalanx` console script is not installed (pip install -e .)")
    return exe


def _timed_process(cmd: list[str], env: dict[str, str]) -> tuple[float, float, str, str]:
    """Wall and CPU (user + sys) seconds of one subprocess, its stdout and stderr."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}\n{proc.stderr[-3000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, proc.stdout, proc.stderr


_IMPORT_LINE = re.compile(r"^import time:\s+(\d+) \|\s+(\d+) \|( *)(\S+)\s*$")


def _importtime(stderr: str) -> tuple[list[str], float, list[tuple[str, float]]]:
    """From `-X importtime` output: every module in import order, the total import time of
    top-level imports [s], and the top-level packages by cumulative time (first level only)."""
    modules, total, by_pkg = [], 0.0, {}
    for line in stderr.splitlines():
        m = _IMPORT_LINE.match(line)
        if not m:
            continue
        cumulative, depth, name = int(m.group(2)) * 1e-6, len(m.group(3)) // 2, m.group(4)
        modules.append(name)
        if depth == 0:
            total += cumulative
            pkg = name.split(".")[0]
            by_pkg[pkg] = by_pkg.get(pkg, 0.0) + cumulative
    # importtime prints a module after its children: imports complete in this order
    return modules, total, sorted(by_pkg.items(), key=lambda kv: -kv[1])


def _median(xs: list[float]) -> float:
    return statistics.median(xs) if xs else float("nan")


def _summary(ends, end_cpus, children) -> dict:
    end = _median(ends)
    solve = _median([c["solve"] for c in children])
    names: list[str] = []
    for c in children:
        names += [k for k in c["phases"] if k not in names]
    phases = {k: _median([c["phases"].get(k, 0.0) for c in children]) for k in names}
    phases["interpreter exit"] = _median([c["exit"] for c in children])
    inside = {
        k: {
            kind: _median([c["jax"].get(k, {}).get(kind, 0.0) for c in children])
            for kind in ("trace", "lower", "compile")
        }
        for k in names
    }
    return {
        "end_to_end": end,
        "end_to_end_runs": ends,
        "end_to_end_cpu": _median(end_cpus),
        "solve": solve,
        "overhead": end - solve,
        "phases": phases,
        "jax": inside,
        "last": children[-1],
    }


def _print(label: str, r: dict, imports: tuple[float, list]) -> None:
    print(f"\n== {label}")
    print(f"{'phase':<34}{'median [s]':>11}   JAX inside (trace / lower / compile)")
    for k, v in r["phases"].items():
        jx = r["jax"].get(k, {})
        inside = ""
        if any(x > 0.0005 for x in jx.values()):
            inside = " / ".join(f"{jx[kind]:.2f}" for kind in ("trace", "lower", "compile"))
        print(f"  {k:<32}{v:>11.2f}   {inside}")
    print(f"  {'(re-solve in the same process)':<32}{r['solve']:>11.2f}")
    last = r["last"]
    print(
        f"compile requests {last['cache_requests']}, persistent-cache hits "
        f"{last['cache_hits']}; heavy modules loaded: {', '.join(last['heavy']) or 'none'}"
    )
    total, by_pkg = imports
    print(
        f"imports (-X importtime, top level, inflated by the profiling): {total:.2f} s; "
        + ", ".join(f"{k} {v:.2f}" for k, v in by_pkg[:8])
    )
    runs = ", ".join(f"{x:.2f}" for x in r["end_to_end_runs"])
    print(
        f"end to end {r['end_to_end']:.2f} s wall ({runs}), {r['end_to_end_cpu']:.2f} s CPU; "
        f"in-process solve {r['solve']:.2f} s"
    )
    verdict = "meets" if r["overhead"] <= TARGET else "misses"
    print(
        f"overhead = end to end - in-process solve = {r['overhead']:.2f} s "
        f"({verdict} the {TARGET:g} s target)"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--scenario", default="paper-sine")
    p.add_argument("--repeats", type=int, default=5, help="processes per measurement")
    p.add_argument("--solves", type=int, default=2, help="in-process re-solves (best is kept)")
    p.add_argument(
        "--cache-dir",
        default=None,
        help="PHALANX_CACHE_DIR for every process (default: the user's, ~/.cache/phalanx/jax)",
    )
    p.add_argument(
        "--tree",
        action="append",
        default=[],
        metavar="LABEL=SRC",
        help="another phalanx source folder (its src/, e.g. from `git archive HEAD src`) "
        "measured in the same run, alternating with this one, for a before/after ratio "
        "(repeatable)",
    )
    p.add_argument("--json", default=None, help="also write the numbers to this file")
    args = p.parse_args()

    env = dict(os.environ)
    if args.cache_dir:
        env["PHALANX_CACHE_DIR"] = args.cache_dir
    trees: dict[str, dict[str, str]] = {}
    for item in args.tree:
        label, _, src = item.partition("=")
        path = os.pathsep.join([src, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
        trees[label] = {**env, "PYTHONPATH": path}
    trees["this tree"] = env
    exe = _phalanx()
    tmp = Path(tempfile.mkdtemp(prefix="phalanx-bench-startup-"))
    run_cmd = [exe, "run", args.scenario, "--no-figures", "--quiet", "--out", str(tmp / "out")]
    floor_cmd = [sys.executable, "-c", "import jax, diffrax, equinox; jax.numpy.zeros(1)"]
    xarray_floor_cmd = [sys.executable, "-c", FLOOR]
    data: dict[str, dict] = {t: {"ends": [], "cpus": [], "children": []} for t in trees}
    pass_walls, jax_walls, floor_walls = [], [], []
    try:
        for label, tree_env in trees.items():
            for _ in range(2):  # warm JAX's persistent cache and phalanx's program cache
                _timed_process(run_cmd, tree_env)
            # the modules the command imports, and their cost (importtime adds its own)
            _, _, _, err = _timed_process(run_cmd, {**tree_env, "PYTHONPROFILEIMPORTTIME": "1"})
            modules, total, by_pkg = _importtime(err)
            data[label].update(modules=modules, imports=(total, by_pkg))
        for _ in range(args.repeats):
            for label, tree_env in trees.items():
                d = data[label]
                wall, cpu, _, _ = _timed_process(run_cmd, tree_env)
                d["ends"].append(wall)
                d["cpus"].append(cpu)
                spec = {
                    "modules": d["modules"],
                    "scenario": args.scenario,
                    "out": str(tmp / "child"),
                    "solves": args.solves,
                    "spawned": time.time(),
                }
                cmd = [sys.executable, __file__, _CHILD, json.dumps(spec)]
                _, _, out, _ = _timed_process(cmd, tree_env)
                child = json.loads(out.strip().splitlines()[-1])
                child["exit"] = time.time() - child["printed"]
                d["children"].append(child)
            pass_walls.append(_timed_process([sys.executable, "-c", "pass"], env)[0])
            jax_walls.append(_timed_process(floor_cmd, env)[0])
            floor_walls.append(_timed_process(xarray_floor_cmd, env)[0])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    import jax

    print(
        f"phalanx run {args.scenario} --no-figures --quiet (warm), {args.repeats} processes "
        f"each, jax {jax.__version__}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}"
    )
    results = {}
    for label in trees:
        d = data[label]
        results[label] = _summary(d["ends"], d["cpus"], d["children"])
        _print(label, results[label], d["imports"])
    print(
        f"\nreferences: python -c pass {_median(pass_walls):.2f} s; "
        f"python -c 'import jax, diffrax, equinox; jax.numpy.zeros(1)' {_median(jax_walls):.2f} s; "
        f"python -c '{FLOOR}' {_median(floor_walls):.2f} s"
    )
    after = results["this tree"]
    own = after["overhead"] - _median(floor_walls)
    verdict = "meets" if own <= OWN_TARGET else "misses"
    print(
        f"phalanx's own part = overhead - the import floor (jax, diffrax, equinox, xarray) = "
        f"{own:.2f} s ({verdict} the {OWN_TARGET:g} s target)"
    )
    for label in trees:
        if label != "this tree":
            other = results[label]
            print(
                f"overhead {label} {other['overhead']:.2f} s vs this tree "
                f"{after['overhead']:.2f} s (ratio {other['overhead'] / after['overhead']:.2f}); "
                f"end to end ratio {other['end_to_end'] / after['end_to_end']:.2f}"
            )
    if args.json:
        results["references"] = {"python_pass": pass_walls, "jax_floor": jax_walls,
                                  "import_floor": floor_walls, "own_part": own}  # fmt: skip
        Path(args.json).write_text(json.dumps(results, indent=1, default=str))


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == _CHILD:
        _child(json.loads(sys.argv[2]))
    else:
        main()
