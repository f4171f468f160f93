"""The batch engine: a lane's result does not depend on its neighbours or its position, and a
vmapped batch agrees with the single-run `simulate`."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from phalanx.scenario._build import build
from phalanx.scenario._load import load_scenario
from phalanx.sim._batch import simulate_batch, structure_key
from phalanx.sim._simulate import integrate


def _built(m_b: float, phase: float, t_final: float = 1.0):
    return build(
        load_scenario(
            "paper-sine",
            [
                f"sim.t_final={t_final}",
                f"robots[2].params.m_b={m_b}",
                f"attacks[1].signal.phase={phase}",
            ],
        )
    )


def _same(a, b) -> bool:
    return all(
        np.array_equal(np.asarray(x).view(np.int64), np.asarray(y).view(np.int64))
        for x, y in zip(jax.tree.leaves(a.record), jax.tree.leaves(b.record), strict=True)
    ) and np.array_equal(a.ts, b.ts)


@pytest.mark.slow
def test_lanes_are_independent_and_match_single_runs():
    a, b = _built(27.0, 0.3), _built(33.0, 2.0)
    assert structure_key(a.loop, a.y0, 1.0, 100.0, a.settings, a.guards) == structure_key(
        b.loop, b.y0, 1.0, 100.0, b.settings, b.guards
    )
    args = (a.t_final, a.sample_rate, a.settings, a.guards)
    ab = simulate_batch([a.loop, b.loop], [a.y0, b.y0], *args, width=2)
    ba = simulate_batch([b.loop, a.loop], [b.y0, a.y0], *args, width=2)
    a_alone = simulate_batch([a.loop], [a.y0], *args, width=2)[0]  # padded
    assert _same(ab[0], ba[1]) and _same(ab[1], ba[0]) and _same(ab[0], a_alone)
    assert ab[0].num_steps == a_alone.num_steps
    single = integrate(a.loop, a.y0, *args)
    # measured: vmapped and single-run results are bit-identical on XLA CPU today; the sweep
    # does not rely on it (it replays through simulate_batch with the stored width)
    np.testing.assert_allclose(single.record.e1, ab[0].record.e1, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_failed_lane_does_not_disturb_others():
    a = _built(30.0, 0.0)
    bad = build(
        load_scenario("paper-sine", ["sim.t_final=1.0", "robots[1].velocity=[80.0, 0.0]"])
    )  # fails at t = 0 (speed guard)
    args = (a.t_final, a.sample_rate, a.settings, a.guards)
    out = simulate_batch([bad.loop, a.loop], [bad.y0, a.y0], *args, width=2)
    assert out[0].failure is not None and "maximum speed" in out[0].failure.message()
    assert out[0].ts.shape == (1,)
    alone = simulate_batch([a.loop], [a.y0], *args, width=2)[0]
    assert out[1].failure is None and _same(out[1], alone)
