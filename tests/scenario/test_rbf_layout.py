"""RBFN layout in scenario files: lattice levels or explicit centres, per follower."""

from __future__ import annotations

import itertools

import jax
import numpy as np
import pytest

from phalanx.control._rbf import CentreBasis, LatticeBasis
from phalanx.scenario._build import build
from phalanx.scenario._load import ScenarioError, load_scenario

LATTICE = [list(c) for c in itertools.product([-1.0, 0.0, 1.0], repeat=6)]


def _basis_of(built, slot: int):
    for group in built.loop.controllers:
        if slot in group.slots:
            k = group.slots.index(slot)
            return jax.tree.map(lambda a, k=k: a[k], group.controller.basis)
    raise AssertionError(slot)


def test_explicit_centres_equal_to_the_lattice_give_the_same_basis():
    lattice = build(load_scenario("paper-sine"))
    explicit = build(load_scenario("paper-sine", [f"controller.rbf.centres={LATTICE}"]))
    a, b = _basis_of(lattice, 0), _basis_of(explicit, 0)
    assert isinstance(a, LatticeBasis) and isinstance(b, CentreBasis)
    x = np.random.default_rng(0).normal(size=6)
    np.testing.assert_allclose(np.asarray(b(x)), np.asarray(a(x)), rtol=1e-13, atol=1e-15)


def test_followers_with_different_layouts_form_separate_groups():
    built = build(
        load_scenario(
            "paper-sine", ["robots[1].controller.rbf.centres=[[0,0,0,0,0,0],[1,1,1,1,1,1]]"]
        )
    )
    layouts = sorted((g.slots, type(g.controller.basis).__name__) for g in built.loop.controllers)
    assert layouts == [((0,), "CentreBasis"), ((1, 2, 3), "LatticeBasis")]
    assert built.y0.ctrl[[g.slots for g in built.loop.controllers].index((0,))].W.shape == (1, 2, 2)


@pytest.mark.parametrize(
    "override, path",
    [
        ("controller.rbf.centres=[[0,0,0]]", "controller.rbf.centres[0]"),
        ("controller.rbf.centres=[]", "controller.rbf.centres"),
        ("robots[2].controller.rbf.centres=[[0,0,0,0,0,'x']]", "robots[2].controller.rbf.centres"),
    ],
)
def test_bad_centres_name_the_key(override, path):
    with pytest.raises(ScenarioError) as err:
        load_scenario("paper-sine", [override])
    assert any(p.path.startswith(path) for p in err.value.problems), err.value.render()
