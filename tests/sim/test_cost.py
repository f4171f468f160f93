"""The pre-run cost estimate (sim/_cost.py) is a bound of what a run allocates and of the steps
it takes at least, on runs that do run."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import phalanx as px
from phalanx.scenario._build import check_cost
from phalanx.sim import _cost

pytestmark = pytest.mark.timeout(600)


@pytest.mark.parametrize("name", ["paper-sine", "tree-20"])
def test_record_floats_is_the_traced_record(name):
    built = px.build(px.load_scenario(name))
    shape = jax.eval_shape(built.loop.record, jnp.asarray(0.0), built.y0)
    floats = 1 + sum(int(np.prod(leaf.shape)) for leaf in jax.tree.leaves(shape))
    assert _cost.record_floats(built.loop.n_robots, len(built.loop.followers)) == floats


def test_memory_refusal_names_the_key_and_what_fits():
    built = px.build(px.load_scenario("paper-sine"))
    from phalanx.scenario._build import run_demand

    demand = run_demand(built)
    assert _cost.problems(demand, memory=64 * 2**30) == []
    ((key, message),) = _cost.problems(demand, memory=_cost.PROCESS_BYTES + 20 * 2**20)
    assert key == "sim.t_final" and "8e+03 output samples" in message and "fit in" in message


def test_steps_lower_bound_holds_on_a_run():
    """The fewest steps the estimate claims are at most the steps a real run takes."""
    scn = px.load_scenario("paper-sine", set=["sim.t_final=1.0"])
    built = px.build(scn)
    cost = check_cost(built)
    ds = px.simulate(built)
    assert cost.min_steps <= int(ds.attrs["num_steps"])
    assert cost.samples >= ds.sizes["time"]
