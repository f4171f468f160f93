"""The sampled-data batch (sim/_sampled_batch.py): width 1 is `simulate` bit for bit, a lane's
bits depend neither on its neighbours nor on its position, a wider batch agrees with the single
run to rounding, and a lane that fails keeps its samples and its Failure without disturbing
the others."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

import phalanx as px
from phalanx._simulation import run_trajectory
from phalanx.io._results import to_dataset
from phalanx.scenario._build import build
from phalanx.sim._sampled_batch import sampled_structure_key, simulate_sampled_batch


def _built(*changes: str, t_final: float = 0.5):
    scn = px.load_scenario("paper-sine", [f"sim.t_final={t_final}", "sim.control_rate=100",
                                          *changes])  # fmt: skip
    return build(scn)


def _batch(builts, width, settings=None):
    b = builts[0]
    return simulate_sampled_batch(
        [x.loop for x in builts], [x.hardware for x in builts], [x.y0 for x in builts],
        b.t_final, b.sample_rate, settings or b.sampled, [x.guards for x in builts],
        width=width,
    )  # fmt: skip


def _same(a, b) -> bool:
    """Every recorded variable, the times, the failure and the step count, bit for bit."""
    leaves = zip(jax.tree.leaves(a.record), jax.tree.leaves(b.record), strict=True)
    bits = (np.asarray(x).view(np.uint8) for pair in leaves for x in pair)
    return (
        all(np.array_equal(x, y) for x, y in zip(bits, bits, strict=True))
        and np.array_equal(a.ts, b.ts)
        and a.failure == b.failure
        and a.num_steps == b.num_steps
    )


def _max_difference(a, b) -> float:
    return max(
        float(np.max(np.abs(np.asarray(x) - np.asarray(y)), initial=0.0))
        for x, y in zip(jax.tree.leaves(a.record), jax.tree.leaves(b.record), strict=True)
    )


def test_width_one_is_simulate_bit_for_bit():
    b = _built("robots[2].params.m_b=27.0")
    one = _batch([b], 1)[0]
    ds = px.simulate(b)
    mine = to_dataset(b, one)
    assert set(mine.data_vars) == set(ds.data_vars)
    for var in ds.data_vars:
        assert np.array_equal(mine[var].values, ds[var].values, equal_nan=True), var
    assert np.array_equal(mine.time.values, ds.time.values)


@pytest.mark.slow
def test_lanes_are_independent_and_agree_with_single_runs():
    a, c = _built("robots[2].params.m_b=27.0"), _built("robots[2].params.m_b=33.0")
    args = (a.t_final, a.sample_rate, a.sampled, a.guards)
    assert sampled_structure_key(a.loop, a.hardware, a.y0, *args) == sampled_structure_key(
        c.loop, c.hardware, c.y0, *args
    )
    ac, ca, a_alone = _batch([a, c], 3), _batch([c, a], 3), _batch([a], 3)[0]  # padded lanes
    assert _same(ac[0], ca[1]) and _same(ac[1], ca[0]) and _same(ac[0], a_alone)
    assert not _same(ac[0], ac[1])  # the draws do change the runs
    # A vmapped program is vectorised differently from the single run: its lanes agree with
    # `simulate` to rounding (measured 3e-14 over 0.5-1 s; the difference grows with the
    # run, to ~1e-7 over 12 s), not bit for bit. The sweep store records the width.
    for lane, b in zip(ac, (a, c), strict=True):
        single = run_trajectory(b)
        assert np.array_equal(lane.ts, single.ts) and lane.num_steps == single.num_steps
        assert _max_difference(lane, single) < 1e-9


@pytest.mark.slow
def test_a_failing_lane_keeps_its_samples_and_failure_and_spares_the_others():
    ok = _built("robots[2].params.m_b=27.0")
    late = _built("robots[2].params.m_b=33.0", "sim.max_speed=7.0")  # fails in a later chunk
    early = _built("robots[1].velocity=[80.0, 0.0]")  # fails at t = 0
    small = dataclasses.replace(ok.sampled, chunk_events=16)  # several chunks in 0.5 s
    out = _batch([ok, late, early], 3, small)
    alone = _batch([ok], 3, small)[0]
    assert out[0].failure is None and _same(out[0], alone)
    expected = run_trajectory(late)  # the single run of the failing scenario
    assert expected.failure is not None and 0.05 < expected.failure.time < 0.5
    failed = out[1]
    assert failed.failure is not None
    assert failed.failure.robot == expected.failure.robot
    assert failed.failure.quantity == expected.failure.quantity
    assert failed.failure.time == expected.failure.time
    assert np.array_equal(failed.ts, expected.ts) and failed.num_steps == expected.num_steps
    assert _max_difference(failed, expected) < 1e-9
    assert out[2].failure is not None and "maximum speed" in out[2].failure.message()
    assert out[2].ts.shape == (1,)


def test_a_batch_refuses_runs_of_another_structure():
    a, b = _built(), _built("sim.control_rate=50")  # another event table
    with pytest.raises(ValueError, match="share their structure"):
        _batch([a, b], 2)
    with pytest.raises(ValueError, match="do not fit"):
        _batch([a, a, a], 2)
