"""The crash objective `min_distance`: its soft minimum against the hard one, and a synthesis
that drives two followers closer than any unattacked run does."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from tests.safety.test_filter import scenario

import phalanx as px
from phalanx.attack._objective import Trace, make_objective, trace_of_dataset


def _trace(clearance):
    n, f = clearance.shape
    zero = jnp.zeros((n, f))
    return Trace(jnp.linspace(0.0, 1.0, n), zero, zero, jnp.zeros((n, f, 2)),
                 jnp.zeros((n, f, 3)), None, jnp.asarray(clearance))  # fmt: skip


@pytest.mark.parametrize("softness", [0.1, 0.01, 0.001])
def test_the_soft_minimum_is_above_the_minimum_by_at_most_s_log_n(softness):
    rng = np.random.default_rng(1)
    c = rng.uniform(0.2, 3.0, size=(200, 3))
    obj = make_objective("min_distance", 0.0, 1.0, softness=softness)
    value, hard = float(obj(_trace(c))), c.min()
    assert obj.sense == -1.0 and obj.unit == "m"
    assert value >= hard - 1e-12
    assert value <= hard + softness * np.log(c.size) + 1e-12
    assert obj.hard_min_distance(_trace(c)) == hard


def test_a_scenario_without_clearances_is_refused_in_one_line():
    scn = scenario(drop=("safety", "obstacles"))
    scn = scn.replace({f"robots[{k}].radius": None for k in range(3)})
    with pytest.raises(px.AttackError, match="min_distance needs the robots' clearances"):
        px.synthesize_attack(scn, objective="min_distance", links="0", iterations=1, restarts=1)


@pytest.mark.slow
def test_the_crash_attack_brings_the_followers_closer():
    """Without the filter, 3 iterations from no attack: the replayed least clearance falls
    below the unattacked run's, and equals the objective's hard minimum on the replay."""
    scn = scenario({"sim.t_final": 3.0}, drop=("safety",))
    calm = px.safety_metrics(px.simulate(scn)).min_distance.loc[[1, 2]].min()
    syn = px.synthesize_attack(scn, objective="min_distance", budget="v=0.5,omega=0.5",
                               links="0", objective_window=(0.0, 3.0), iterations=3,
                               restarts=1, seed=0)  # fmt: skip
    crashed = px.safety_metrics(syn.dataset).min_distance.loc[[1, 2]].min()
    assert crashed < calm - 0.02
    assert np.isclose(syn.objective.hard_min_distance(trace_of_dataset(syn.dataset)), crashed)
    assert np.isclose(syn.value, syn.optimiser_value, rtol=1e-4)
