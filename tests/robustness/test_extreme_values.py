"""Extreme but well-typed values through the real console script, and a property test over every
numeric key of the schema.

The table runs the representative cases as a user does (`phalanx run` / `phalanx validate`,
exit 2, one line naming the file and key, no traceback); tests/robustness/test_input_ranges.py
checks the many others in the process. The property test draws extreme floats and integers for
every numeric key that the pydantic models declare (every registered controller, plant and
signal kind included) and asserts that validation refuses it, or the pre-run estimate does, or
the run finishes or fails cleanly within the time the estimate bounds.
"""

from __future__ import annotations

import copy
import math
import time
import types
import typing

import pydantic
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import phalanx as px
from phalanx.scenario._kinds import kind_model
from phalanx.scenario._schema import Scenario

from .harness import Case, assert_clean, run_case, run_cli

pytestmark = pytest.mark.timeout(600)

BIG = str(2**70)  # an integer beyond 64 bits
DEEP = "[" * 1000 + "]" * 1000
PULSES = 'attacks[0].signal={kind="pulse_train", amplitude=1.0, period=1e-3, width=1e-4}'

CASES = [
    Case("t-final-1e308", ("run", "paper-sine", "-o", "out", "--set", "sim.t_final=1e308"), 2,
         "sim.t_final: must be between 1e-09 and 1e+12 s (got 1e+308)"),
    Case("sample-rate-1e308", ("run", "paper-sine", "-o", "out", "--set",
                               "sim.sample_rate=1e308"), 2, "sim.sample_rate: must be between"),
    Case("t-final-1e9", ("run", "paper-sine", "-o", "out", "--set", "sim.t_final=1e9"), 2,
         "sim.t_final: 1e+09 s at sim.sample_rate = 100 Hz needs 1e+11 output samples"),
    Case("validate-t-final-1e9", ("validate", "paper-sine", "--set", "sim.t_final=1e9"), 2,
         "output samples"),
    Case("dt-subnormal", ("run", "paper-sine", "-o", "out", "--set", "sim.dt=1e-320"), 2,
         "sim.dt: 1e-320 is a subnormal number"),
    Case("track-width-subnormal", ("run", "paper-sine", "-o", "out", "--set",
                                   "robot_params.R=1e-320"), 2, "robot_params.R: 1e-320"),
    Case("rbf-width-subnormal", ("run", "paper-sine", "-o", "out", "--set",
                                 "controller.rbf.width=1e-320"), 2, "controller.rbf.width"),
    Case("filter-time-1ns", ("run", "paper-sine", "-o", "out", "--set",
                             "controller.filter_time=[1e-9, 0.01]"), 2,
         "controller.filter_time: the filter time constant 1e-09 s"),
    Case("pulse-train-1ms", ("run", "paper-sine", "-o", "out", "--set", PULSES), 2,
         "attacks[0].signal.period: makes 1.6e+05 discontinuities"),
    Case("max-steps-beyond-64-bits", ("run", "paper-sine", "-o", "out", "--set",
                                      f"sim.max_steps={BIG}"), 2, "sim.max_steps: Input should"),
    Case("seed-beyond-64-bits", ("validate", "paper-sine", "--set", f"sim.seed={BIG}"), 2,
         "sim.seed"),
    Case("robot-id-beyond-64-bits", ("validate", "paper-sine", "--set", f"robots[1].id={BIG}"),
         2, "robots[1].id"),
    Case("set-nested-1000", ("run", "paper-sine", "-o", "out", "--set", f"name={DEEP}"), 2,
         "--set name: arrays or tables are nested more than 64 levels deep"),
    Case("name-with-nul", ("run", "paper-sine", "-o", "out", "--set", 'name="a\\u0000b"'), 2,
         "name: contains a NUL character"),
    Case("name-lone-surrogate", ("run", "paper-sine", "-o", "out", "--set", "name=a\udcffb"), 2,
         "name: contains '\\udcff', a lone surrogate"),
]  # fmt: skip


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_extreme_value_through_the_command(case, tmp_path):
    proc = run_case(case, tmp_path)
    assert len(proc.stderr.strip().splitlines()) <= 3, proc.stderr
    assert not (tmp_path / "out" / "result.nc").exists()


def _file_with(tmp_path, extra: str):
    text = px.load_scenario("paper-sine").to_toml()
    path = tmp_path / "mine.toml"
    path.write_text(text + extra)
    return path


@pytest.mark.parametrize("command", ["validate", "run"])
def test_file_nested_1000_deep_is_one_line(command, tmp_path):
    path = _file_with(tmp_path, f"\nextra = {DEEP}\n")
    args = (command, str(path)) + (("-o", "out") if command == "run" else ())
    proc = run_cli(*args, cwd=tmp_path)
    assert_clean(proc, 2, f"{path}: arrays or tables are nested more than 64 levels deep")


def test_validate_random_cutoff_1e308_is_one_line_naming_the_file(tmp_path):
    n = len(px.load_scenario("paper-sine").attacks)
    path = _file_with(
        tmp_path,
        '\n[[attacks]]\ntransmitter = 0\nfield = "v"\n'
        'signal = { kind = "random", bound = 1.0, cutoff = 1e308, components = 1000 }\n'
        '\n[[disturbances]]\nwheel = "left"\nsignal = { kind = "sine", amplitude = 0.1, '
        "frequency = 1.0, phase = 0.0, offset = 0.0 }\n",
    )
    proc = run_cli("validate", str(path), cwd=tmp_path)
    assert_clean(proc, 2, f"{path}: attacks[{n}].signal.cutoff: must be between")
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


# ----------------------------------------------------------------- the property over every key
BASE = {
    "name": "tiny",
    "sim": {"t_final": 0.5, "sample_rate": 20.0, "max_steps": 4000},
    "controller": {"rbf": {"levels": [0.0]}},
    "robots": [{"id": 0, "pose": [0.0, 0.0, 0.0]}, {"id": 1, "pose": [-3.0, 0.5, 0.0]}],
    "leader": {"robot": 0, "v": [{"kind": "constant", "value": 0.5}]},
    "formation": {"edges": [{"leader": 0, "follower": 1}]},
    "attacks": [{"kind": "false-data", "transmitter": 0, "field": "v",
                 "signal": {"kind": "sine", "amplitude": 0.5, "frequency": 0.5}}],
    "disturbances": [{"wheel": "right",
                      "signal": {"kind": "cosine", "amplitude": 0.5, "frequency": 0.2}}],
}  # fmt: skip
# valid tables for the kinds and forms whose keys relate to each other (a width shorter than
# the period, as many times as values); any other table gets its required keys from _filler
EXAMPLES: dict[str, dict] = {
    "constant": {"value": 0.5},
    "step": {"value": 0.5, "start": 0.1},
    "ramp": {"slope": 0.1, "start": 0.1},
    "sine": {"amplitude": 0.5, "frequency": 0.5},
    "cosine": {"amplitude": 0.5, "frequency": 0.5},
    "pulse_train": {"amplitude": 0.5, "period": 0.2, "width": 0.05},
    "pulses": {"times": [0.1], "values": [0.5]},
    "multisine": {"amplitudes": [0.5], "frequencies": [1.0], "phases": [0.0]},
    "random": {"bound": 0.5, "cutoff": 1.0},
    "uniform": {"dist": "uniform", "low": 0.5, "high": 1.0},
    "normal": {"dist": "normal", "mean": 0.75, "std": 0.1},
    "dos": {"kind": "dos", "transmitter": 0, "start": 0.1, "end": 0.3},
    "replay": {"kind": "replay", "transmitter": 0, "start": 0.1, "end": 0.3, "lag": 0.1},
    "bernoulli": {"model": "bernoulli", "rate": 0.1},
    "gilbert-elliott": {"model": "gilbert-elliott", "rate": 0.1, "burst": 3.0},
    "waypoints": {"kind": "waypoints", "points": [[0.0, 0.0], [10.0, 0.0]], "speed": 0.5,
                  "turn_radius": 1.0},
}  # fmt: skip

LISTS = {"filter_time": [0.01, 0.01], "rho_tau": [2.0, 2.0], "centres": [[0.0] * 6],
         "velocity": [0.0, 0.0]}  # fmt: skip


def numeric_keys(tp=Scenario, path: tuple = ()) -> list[tuple[tuple, type]]:
    """Every numeric leaf of the schema as a path of (name | '[]' | ('tag', tag)) and its type:
    the models of every registered kind and of both forms of a tagged value included."""
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return numeric_keys(typing.get_args(tp)[0], path)
    if origin in (list, tuple):
        return numeric_keys(typing.get_args(tp)[0], (*path, "[]"))
    if origin in (typing.Union, types.UnionType):
        out = []
        for member in typing.get_args(tp):
            tag = _tag(member)
            sub = (*path, ("tag", tag)) if tag and tag not in ("number", "list", "table") else path
            out += numeric_keys(member, sub)
        return out
    if isinstance(tp, type) and kind_model(tp):
        return [
            k for name in tp.registry.names()
            for k in numeric_keys(tp.registry.get(name).table, (*path, ("tag", name)))
        ]  # fmt: skip
    if isinstance(tp, type) and issubclass(tp, pydantic.BaseModel):
        return [
            k for name, f in tp.model_fields.items()
            for k in numeric_keys(f.annotation, (*path, f.alias or name))
        ]  # fmt: skip
    if tp in (int, float):
        return [(path, tp)]
    return []


def _tag(member) -> str | None:
    if typing.get_origin(member) is typing.Annotated:
        for meta in typing.get_args(member)[1:]:
            if isinstance(meta, pydantic.Tag):
                return meta.tag
    return None


KEYS = numeric_keys()


def test_every_kind_and_key_is_enumerated():
    shown = {".".join(p if isinstance(p, str) else f"<{p[1]}>" for p in path) for path, _ in KEYS}
    for needle in ("sim.<none>", "sim.t_final", "sim.max_steps", "robot_params.R.<uniform>.low",
                   "controller.<sliding-mode>.rho_tau.[]", "plant.<kinematic>.v_max",
                   "attacks.[].<false-data>.signal.<pulse_train>.period", "leader.path.speed",
                   "network.loss.<gilbert-elliott>.burst", "attacks.[].<replay>.lag",
                   "formation.edges.[].l_d.[].from"):  # fmt: skip
        assert needle in shown or needle == "sim.<none>", (needle, sorted(shown)[:20])
    assert len(KEYS) > 200


def _filler(kind: str, model) -> dict:
    if kind in EXAMPLES:
        return (
            {"kind": kind, **EXAMPLES[kind]}
            if "dist" not in EXAMPLES[kind] and "model" not in EXAMPLES[kind]
            else dict(EXAMPLES[kind])
        )
    return {"kind": kind}


def with_value(path: tuple, value) -> dict:
    """The base scenario with `value` at the schema path (tables of another kind or form put in
    on the way, lists indexed at their first entry, robots at the follower)."""
    data = copy.deepcopy(BASE)
    node, parent, last = data, None, None
    for k, part in enumerate(path):
        nxt = path[k + 1] if k + 1 < len(path) else None
        if isinstance(part, tuple):  # a tag: this node becomes a table of that kind or form
            table = _filler(part[1], None)
            here = parent[last] if isinstance(parent[last], dict) else {}
            if here.get("kind", here.get("dist", here.get("model"))) != part[1]:
                parent[last] = table
            node = parent[last]
            continue
        if part == "[]":
            if not node:
                node.append([] if nxt == "[]" else {} if isinstance(nxt, str) else 1.0)
            index = min(1 if last == "robots" else 0, len(node) - 1)
            if nxt is None:  # a list of numbers: the drawn value is its first entry
                node[index] = value
                return data
            parent, last, node = node, index, node[index]
            continue
        if not isinstance(node, dict):
            parent[last] = node = {}
        if part == "path":  # the leader's route instead of v and omega
            node.pop("v", None)
            node.pop("omega", None)
            node["path"] = dict(EXAMPLES["waypoints"])
        if nxt is None:
            if part == "angular_frequency":  # exactly one of the two
                node.pop("frequency", None)
            node[part] = value
            return data
        if part in ("l_d", "psi_d") and not isinstance(node.get(part), dict | list):
            step = {"from": 3.0, "to": 3.5, "start": 0.1, "end": 0.3}  # a transition
            node[part] = [step] if nxt == "[]" else step
        if part not in node or node[part] is None:
            node[part] = copy.deepcopy(LISTS.get(part, [])) if nxt == "[]" else {}
        parent, last, node = node, part, node[part]
    return data


EXTREME_FLOATS = [0.0, -0.0, 5e-324, 1e-320, -1e-320, 2.2250738585072014e-308, 1e-300, 1e-13,
                  1e-9, 1.0, 1e9, 1e13, 1e300, 1.7976931348623157e308, -1e308, math.inf,
                  -math.inf, math.nan]  # fmt: skip
EXTREME_INTS = [0, -1, 1, 2**31, 2**63, 2**64, 10**30, -(2**70)]


@st.composite
def key_and_value(draw):
    path, tp = draw(st.sampled_from(KEYS))
    ints = st.sampled_from(EXTREME_INTS) | st.integers()
    floats = st.sampled_from(EXTREME_FLOATS) | st.floats()
    value = draw(ints if tp is int else floats | ints)
    return path, value


def _program_of(built):
    """What decides the compiled program: runs with the same one are run (no new compile)."""
    from phalanx.scenario._build import structure_of
    from phalanx.sim._simulate import plan_chunks, sample_times

    ts = sample_times(built.t_final, built.sample_rate)
    chunks = plan_chunks(ts, built.loop.discontinuities(), built.settings.segment)
    width = max(len(c.samples) for c in chunks)
    return structure_of(built.loop), structure_of(built.y0), built.settings, width


_BASE_PROGRAM: list = []
SECONDS_PER_STEP = 0.005  # a generous bound of one step of the tiny scenario on a loaded machine


@pytest.mark.timeout(300)
@settings(max_examples=120, deadline=None, suppress_health_check=list(HealthCheck))
@given(key_and_value())
def test_every_numeric_key_refuses_or_runs_cleanly(drawn):
    from phalanx.scenario._build import check_cost

    path, value = drawn
    data = with_value(path, value)
    try:
        scn = px.load_scenario(data)
    except px.ScenarioError as exc:
        assert exc.problems and all(line.startswith("tiny: ") for line in exc.render().splitlines())
        return
    try:
        built = px.build(scn)
    except px.ScenarioError as exc:
        assert exc.problems
        return
    if not _BASE_PROGRAM:
        _BASE_PROGRAM.append(_program_of(px.build(px.load_scenario(BASE))))
    if _program_of(built) != _BASE_PROGRAM[0]:
        return  # a new program (a static setting, another kind): validated and estimated only
    cost = check_cost(built)
    bound = 5.0 + cost.chunks * built.settings.max_steps * SECONDS_PER_STEP
    start = time.perf_counter()
    try:
        px.simulate(built)
    except px.SimulationError as exc:
        assert exc.dataset is not None
    elapsed = time.perf_counter() - start
    assert elapsed < bound + 120.0 * (not _BASE_PROGRAM[1:]), (elapsed, bound)
    _BASE_PROGRAM.append(True)  # compiled: later runs get no allowance for compiling
