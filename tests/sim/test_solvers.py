"""The classical RK4 of phalanx.sim.solvers (order 4) and `plan_chunks` of phalanx.sim.simulate."""

from __future__ import annotations

import functools
import itertools
import math

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phalanx.sim._simulate import plan_chunks, sample_times, segment_splits
from phalanx.sim._solvers import RK4

# ----------------------------------------------------------------------------------- RK4 order


def forced_linear(t, y, args):
    return -y + jnp.sin(t)


def forced_linear_exact(t, y0):
    return (y0 + 0.5) * math.exp(-t) + 0.5 * (math.sin(t) - math.cos(t))


def logistic(t, y, args):
    return y * (1.0 - y)


def logistic_exact(t, y0):
    return 1.0 / (1.0 + (1.0 / y0 - 1.0) * math.exp(-t))


def quartic(t, y, args):
    return t**4


@functools.partial(jax.jit, static_argnums=0)
def rk4_solve(f, y0, t1, dt):
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(f),
        RK4(),
        t0=0.0,
        t1=t1,
        dt0=dt,
        y0=y0,
        stepsize_controller=diffrax.ConstantStepSize(),
        max_steps=4096,
    )
    return sol.ys[-1], sol.stats["num_steps"]


@pytest.mark.parametrize(
    ("f", "exact", "y0", "t1"),
    [(forced_linear, forced_linear_exact, 1.0, 3.0), (logistic, logistic_exact, 0.1, 4.0)],
    ids=["forced-linear", "logistic"],
)
def test_rk4_convergence_order_is_four(f, exact, y0, t1):
    steps = np.array([6, 12, 24, 48, 96])
    errors, counts = [], []
    for n in steps:
        y, num = rk4_solve(f, jnp.asarray(y0), t1, t1 / n)
        errors.append(abs(float(y) - exact(t1, y0)))
        counts.append(int(num))
    # constant step t1/n: n steps (not more: no hidden step adaptation)
    np.testing.assert_array_equal(counts, steps)
    errors = np.array(errors)
    # smallest error ~1e-9 at dt = t1/96, far above float64 round-off (~1e-16 per step)
    assert errors[-1] > 1e-13
    slope = np.polyfit(np.log(t1 / steps), np.log(errors), 1)[0]
    assert 3.8 <= slope <= 4.2, (slope, errors)


def test_rk4_single_step_is_simpson_rule():
    """For y' = f(t) one RK4 step is Simpson's rule: exact for cubics, h^5/120 short of the
    quartic (int_0^1 t^4 = 1/5, Simpson = (0 + 4/16 + 1)/6 = 5/24). This pins c and b."""
    y, num = rk4_solve(quartic, jnp.asarray(0.0), 1.0, 1.0)
    assert int(num) == 1
    assert float(y) == pytest.approx(5.0 / 24.0, abs=1e-15)


def test_rk4_declares_order_four():
    assert RK4().order(None) == 4


# --------------------------------------------------------------------------------- plan_chunks


@st.composite
def chunk_problems(draw):
    t_final = draw(st.floats(0.5, 30.0))
    rate = draw(st.sampled_from([1.0, 7.3, 10.0, 100.0]))
    ts = sample_times(t_final, rate)
    t_final = float(ts[-1])
    segment = draw(st.floats(0.3, 40.0))
    splits = np.concatenate([[0.0, t_final], segment_splits(t_final, segment)])
    # jumps: anywhere (also outside (0, t_final)), exactly at samples, at segment splits (0 and
    # t_final among them), one float either side of those, and duplicates
    anywhere = st.floats(-1.0, t_final + 1.0)
    at_sample = st.sampled_from(ts.tolist())
    at_split = st.sampled_from(splits.tolist())
    beside = st.tuples(at_sample | at_split, st.sampled_from([-np.inf, np.inf])).map(
        lambda p: float(np.nextafter(*p))
    )
    jumps = draw(st.lists(anywhere | at_sample | at_split | beside, max_size=12))
    if jumps and draw(st.booleans()):
        jumps = jumps + jumps[:2]  # duplicates
    return ts, np.array(jumps, dtype=np.float64), segment


@settings(max_examples=300, deadline=None)
@given(chunk_problems())
def test_plan_chunks_properties(problem):
    ts, jumps, segment = problem
    t_final = float(ts[-1])
    chunks = plan_chunks(ts, jumps, segment)
    inner = np.unique(jumps[(jumps > 0.0) & (jumps < t_final)])

    # tile [0, t_final]: contiguous, each boundary either shared or "one float before a jump"
    assert chunks[0].t0 == 0.0
    assert chunks[-1].t1 == t_final
    for a, b in itertools.pairwise(chunks):
        assert a.t0 < b.t0
        if b.t0 in inner:
            assert a.t1 == np.nextafter(b.t0, -np.inf)
        else:
            assert a.t1 == b.t0
    for c in chunks:
        assert c.t0 <= c.t1
        # no discontinuity inside a chunk or at its end (only at its start)
        assert not np.any((inner > c.t0) & (inner <= c.t1)), (c, inner)

    # every discontinuity starts a chunk, and so does every segment split
    starts = {c.t0 for c in chunks}
    assert set(inner.tolist()) <= starts
    splits = segment_splits(t_final, segment)
    assert set(splits.tolist()) <= starts
    np.testing.assert_allclose(np.diff(np.concatenate([[0.0], splits])), segment)

    # every sample index exactly once, in order, each inside its chunk's [t0, t1]
    idx = np.concatenate([c.samples for c in chunks])
    np.testing.assert_array_equal(idx, np.arange(len(ts)))
    for c in chunks:
        assert np.all(ts[c.samples] >= c.t0)
        assert np.all(ts[c.samples] <= c.t1)


def test_plan_chunks_worked_example():
    ts = np.linspace(0.0, 4.0, 9)  # 0, 0.5, ..., 4
    chunks = plan_chunks(ts, np.array([1.0, 2.5, 0.0, 4.0, 7.0, 2.5]), segment=2.0)
    before = np.nextafter
    assert [(c.t0, c.t1) for c in chunks] == [
        (0.0, before(1.0, -np.inf)),
        (1.0, 2.0),  # the segment split at 2 is not a jump: shared boundary
        (2.0, before(2.5, -np.inf)),
        (2.5, 4.0),
    ]
    assert [c.samples.tolist() for c in chunks] == [[0, 1], [2, 3], [4], [5, 6, 7, 8]]
