"""The bundled examples beyond the paper: each validates and builds; the 20-robot tree converges.

tree-20 bound: measured with `phalanx run tree-20 --set sim.t_final=30` (Tsit5, rtol 1e-6) the
largest errors over the 19 followers are, at t = 5 s, |e1| = 2.3 m and |e2| = 0.35 rad; at 10 s
0.108 m, 0.051 rad; at 15 s 0.099 m, 0.038 rad; at 20 s 0.064 m, 0.031 rad. The test runs 15 s
(to stay fast) and asserts 0.2 m and 0.08 rad at 15 s, a factor of about 2. (Over 25-26 s, the
step of the leader's omega at 25 s swings the two deepest right-hand robots 8 and 19 to
|e2| = 0.95 rad before they settle again: errors grow along long chains.)
"""

from __future__ import annotations

import numpy as np
import pytest

from phalanx.scenario._build import build
from phalanx.scenario._load import bundled_description, load_scenario
from phalanx.sim._simulate import integrate

NEW = (
    "tree-20",
    "wedge-to-column",
    "uncertain-random",
    "v-through-gap",
    "crossing-branches",
    "tree-20-obstacles",
)


@pytest.mark.parametrize("name", NEW)
def test_bundled_example_validates_builds_and_is_described(name):
    built = build(load_scenario(name))
    assert bundled_description(name)
    assert built.loop.discontinuities().size >= 0


def depth(parent: dict[int, int], node: int) -> int:
    return 0 if node not in parent else 1 + depth(parent, parent[node])


def test_tree_20_is_a_deep_tree():
    scn = load_scenario("tree-20")
    parent = scn.parent_of()
    assert len(scn.robots) == 20
    assert max(depth(parent, r.id) for r in scn.robots) >= 4


@pytest.mark.slow
def test_tree_20_converges_on_a_short_horizon():
    built = build(load_scenario("tree-20", ["sim.t_final=15", "sim.sample_rate=10"]))
    traj = integrate(
        built.loop, built.y0, built.t_final, built.sample_rate, built.settings, built.guards
    )
    assert traj.failure is None
    e1, e2 = np.abs(np.asarray(traj.record.e1)), np.abs(np.asarray(traj.record.e2))
    assert e1.max() > 1.0  # the formation is disturbed (the leader drives off) and recovers
    assert e1[-1].max() < 0.2 and e2[-1].max() < 0.08


def test_wedge_to_column_reference_reaches_the_column():
    built = build(load_scenario("wedge-to-column"))
    ref = built.loop.reference
    for t, l_expect, psi_expect in [(0.0, [3, 3, 3, 3], None), (50.0, [3, 6, 6, 6], [0, 0, 0, 0])]:
        value, rate = ref(np.float64(t))
        np.testing.assert_allclose(np.asarray(value)[:, 0], l_expect, atol=1e-15)
        if psi_expect is not None:
            np.testing.assert_allclose(np.asarray(value)[:, 1], psi_expect, atol=1e-15)
        np.testing.assert_array_equal(np.asarray(rate), 0.0)
    assert {30.0, 40.0} <= set(built.loop.discontinuities().tolist())
