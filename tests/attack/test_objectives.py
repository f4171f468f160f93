"""The objectives agree with phalanx's metrics where they overlap, the smooth max and the soft
exit time tend to what they relax, and a bad objective is refused."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import phalanx as px
from phalanx.attack._objective import Trace, make_objective, soft_exit_time, trace_of_dataset

jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="module")
def run():
    return px.simulate(px.load_scenario("paper-sine", set={"sim.t_final": 4.0}))


@pytest.mark.filterwarnings("ignore::phalanx.MetricWarning")  # 4 s: some never settle
def test_rms_is_the_fleet_mean_of_the_metrics_table(run):
    table = px.metrics(run, window="2:4")
    trace = trace_of_dataset(run)
    for q in ("e1", "e2"):
        value = float(make_objective(f"rms_{q}", 2.0, 4.0)(trace))
        assert value == pytest.approx(float(table[f"rms_{q}"].mean()), rel=1e-12)
    one = float(make_objective("rms_e1", 2.0, 4.0, follower_slot=2, follower_id=3)(trace))
    assert one == pytest.approx(float(table.loc[3, "rms_e1"]), rel=1e-12)


def test_ise_is_the_trapezoid_of_e_squared(run):
    trace = trace_of_dataset(run)
    t = np.asarray(trace.time)
    inside = (t >= 1.0) & (t <= 4.0)
    e1 = np.asarray(trace.e1)[inside]
    ref = np.sum(np.trapezoid(e1**2, t[inside], axis=0))
    assert float(make_objective("ise_e1", 1.0, 4.0)(trace)) == pytest.approx(ref, rel=1e-12)


def test_smooth_max_is_below_the_max_and_tends_to_it(run):
    trace = trace_of_dataset(run)
    t = np.asarray(trace.time)
    true_max = np.max(np.abs(np.asarray(trace.e1)[(t >= 1.0) & (t <= 4.0)]))
    last = 0.0
    for p in (2.0, 16.0, 256.0):
        value = float(make_objective("max_e1", 1.0, 4.0, power=p)(trace))
        assert last <= value <= true_max * (1 + 1e-12)
        last = value
    assert last == pytest.approx(true_max, rel=0.05)


def test_soft_exit_time_tends_to_the_first_exit():
    t = jnp.linspace(0.0, 10.0, 1001)
    e = 0.01 + 0.01 * t  # leaves the band 0.05 at t = 4
    for s, tol in ((1e-3, 0.3), (1e-5, 0.02)):
        assert float(soft_exit_time(t, e, 0.05, s)) == pytest.approx(4.0, abs=tol)
    never = float(soft_exit_time(t, 0.0 * t, 0.05, 1e-4))
    assert never == pytest.approx(10.0, abs=1e-9)
    obj = make_objective("exit_time", 0.0, 10.0, band=0.05)
    trace = Trace(t, e[:, None], e[:, None], jnp.zeros((1001, 0)), jnp.zeros((1001, 0)))
    assert obj.sense == -1.0
    assert obj.hard_exit_time(trace) == pytest.approx(4.01, abs=1e-9)


def test_custom_objective_and_unknown_names():
    obj = make_objective(lambda tr: jnp.max(tr.e1), 0.0, 1.0)
    trace = Trace(jnp.zeros(3), jnp.arange(3.0)[:, None], jnp.zeros((3, 1)),
                  jnp.zeros((3, 0)), jnp.zeros((3, 0)))  # fmt: skip
    assert float(obj(trace)) == 2.0
    with pytest.raises(px.AttackError, match="did you mean 'rms_e1'"):
        make_objective("rms_e11", 0.0, 1.0)
    with pytest.raises(px.AttackError, match="power"):
        make_objective("max_e1", 0.0, 1.0, power=-2.0)
