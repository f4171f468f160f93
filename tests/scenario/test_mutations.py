"""Property test: a mutated valid scenario (a key deleted, a value of another type, an unknown
key, a number set to NaN / negative / huge, a table entry duplicated) is either valid or
rejected with a ScenarioError whose every problem has a message — never another exception."""

from __future__ import annotations

import copy
import math
import tomllib

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from phalanx.scenario._load import (
    ScenarioError,
    bundled_dir,
    bundled_names,
    resolve,
    validate_scenario,
)


def _load(name: str) -> dict:
    return tomllib.loads((bundled_dir() / f"{name}.toml").read_text())


BASES = {name: _load(name) for name in bundled_names()}


def _slots(node, path=()):
    """Every (container, key) in the data, depth first."""
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for key, value in items:
        yield node, key, (*path, key)
        if isinstance(value, dict | list):
            yield from _slots(value, (*path, key))


REPLACEMENTS = st.sampled_from(
    ["text", True, [], {}, [1.0, "x"], {"kind": "sine"}, math.nan, math.inf, -1.0, 1e300, 0, -7]
)


@st.composite
def mutated(draw):
    data = copy.deepcopy(BASES[draw(st.sampled_from(sorted(BASES)))])
    for _ in range(draw(st.integers(1, 3))):
        slots = list(_slots(data))
        node, key, _ = slots[draw(st.integers(0, len(slots) - 1))]
        action = draw(st.sampled_from(["delete", "replace", "unknown", "number", "duplicate"]))
        if action == "delete":
            if isinstance(node, dict):
                del node[key]
            else:
                node.pop(key)
        elif action == "replace":
            # copied: a later mutation must not alter the strategy's shared list / table objects
            node[key] = copy.deepcopy(draw(REPLACEMENTS))
        elif action == "unknown" and isinstance(node[key], dict):
            node[key][draw(st.sampled_from(["tfinal", "kindd", "x", "dist", "from"]))] = 1.0
        elif action == "number" and isinstance(node[key], int | float):
            node[key] = draw(st.sampled_from([math.nan, -math.inf, -node[key], 1e308 * 10, 1e20]))
        elif action == "duplicate" and isinstance(node[key], list) and node[key]:
            node[key].append(copy.deepcopy(node[key][draw(st.integers(0, len(node[key]) - 1))]))
    return data


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_mutated_scenario_is_valid_or_a_clean_scenario_error(data):
    try:
        scn = validate_scenario(data, "mutated.toml")
    except ScenarioError as err:
        assert err.problems
        assert all(p.message.strip() for p in err.problems)
        assert "Traceback" not in err.render()
        return
    resolve(scn)  # a valid scenario also resolves (draws) without error
