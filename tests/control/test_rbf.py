"""Gaussian RBF bases (Section 2.2): phi_l(X) = exp(-|X - xi_l|^2 / eta).

`LatticeBasis` evaluates the paper's 729-node lattice {-1, 0, 1}^6 as an outer product; here it
is compared with the naive formula over its own `centres()` and over an independently built
itertools.product lattice (C order: the first input axis varies slowest, as itertools.product).
"""

from __future__ import annotations

import itertools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phalanx.control._rbf import CentreBasis, LatticeBasis

LEVELS = (-1.0, 0.0, 1.0)
WIDTH = 2.0
DIM = 6
PAPER = LatticeBasis(levels=jnp.asarray(LEVELS), width=jnp.asarray(WIDTH), dim=DIM)
PRODUCT = np.array(list(itertools.product(LEVELS, repeat=DIM)))  # (729, 6), last axis fastest

paper_phi = jax.jit(PAPER.__call__)
evaluate = eqx.filter_jit(lambda basis, x: basis(x))


def naive(x: np.ndarray, centres: np.ndarray, eta: float) -> np.ndarray:
    return np.array([np.exp(-np.dot(x - c, x - c) / eta) for c in centres])


inputs = st.lists(st.floats(-3.0, 3.0), min_size=DIM, max_size=DIM).map(np.array)


def test_paper_lattice_size_and_centres():
    assert PAPER.size == 729
    centres = np.asarray(PAPER.centres())
    assert centres.shape == (729, DIM)
    assert len({tuple(c) for c in centres}) == 729
    np.testing.assert_array_equal(centres, PRODUCT)  # C order
    np.testing.assert_array_equal(centres[1], [-1, -1, -1, -1, -1, 0])
    np.testing.assert_array_equal(centres[3**5], [0, -1, -1, -1, -1, -1])


@settings(max_examples=100, deadline=None)
@given(inputs)
def test_lattice_equals_naive_formula(x):
    phi = np.asarray(paper_phi(jnp.asarray(x)))
    assert phi.shape == (729,)
    # 18 exponentials multiplied vs 729 exponentials of sums: agreement to a few ulps
    np.testing.assert_allclose(phi, naive(x, PRODUCT, WIDTH), rtol=1e-12, atol=0)
    np.testing.assert_allclose(phi, naive(x, np.asarray(PAPER.centres()), WIDTH), rtol=1e-12)
    # |X - xi|^2 <= 6 * 4^2 = 96 for |X_k| <= 3, so phi >= exp(-48) > 0
    assert np.all(phi > 0.0)
    assert np.all(phi <= 1.0)


@pytest.mark.parametrize(
    "x", [(1, 0, 0, 0, 0, -1), (-1, 1, 0, 1, -1, 0), (0, 0, 0, 0, 0, 0), (1, 1, 1, 1, 1, 1)]
)
def test_lattice_node_ordering(x):
    """At X = a node, that node's activation is exactly 1 and sits at its C-order index."""
    index = sum((int(v) + 1) * 3 ** (DIM - 1 - k) for k, v in enumerate(x))
    phi = np.asarray(paper_phi(jnp.asarray(x, dtype=jnp.float64)))
    assert phi[index] == 1.0
    assert int(np.argmax(phi)) == index
    assert np.sum(phi == 1.0) == 1


@pytest.mark.parametrize("dim", [1, 2, 3, 4])  # odd and even splits into two half-lattices
@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.floats(-2.0, 2.0), min_size=4, max_size=4).map(np.array),
    st.floats(0.3, 5.0),
)
def test_asymmetric_lattice_order(dim, x, eta):
    """Unequally spaced, asymmetric levels: an ordering or level-mixing error cannot hide."""
    levels = (-1.0, 0.25, 2.0, 3.5)
    x = x[:dim]
    basis = LatticeBasis(levels=jnp.asarray(levels), width=jnp.asarray(eta), dim=dim)
    grid = np.array(list(itertools.product(levels, repeat=dim)))
    assert basis.size == 4**dim
    np.testing.assert_array_equal(np.asarray(basis.centres()), grid)
    np.testing.assert_allclose(
        np.asarray(evaluate(basis, jnp.asarray(x))), naive(x, grid, eta), rtol=1e-12
    )


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-2.0, 2.0), min_size=7 * DIM, max_size=7 * DIM).map(
        lambda v: np.reshape(v, (7, DIM))
    ),
    inputs,
    st.floats(0.5, 5.0),
)
def test_centre_basis_equals_naive_formula(centres, x, eta):
    basis = CentreBasis(centres_=jnp.asarray(centres), width=jnp.asarray(eta))
    assert basis.size == 7
    np.testing.assert_array_equal(np.asarray(basis.centres()), centres)
    phi = np.asarray(evaluate(basis, jnp.asarray(x)))
    np.testing.assert_allclose(phi, naive(x, centres, eta), rtol=1e-12)
    assert np.all((phi > 0.0) & (phi <= 1.0))


def test_centre_basis_matches_lattice_on_the_lattice():
    basis = CentreBasis(centres_=PAPER.centres(), width=jnp.asarray(WIDTH))
    x = jnp.array([0.3, -1.2, 2.0, 0.0, -0.7, 1.1])
    np.testing.assert_allclose(np.asarray(evaluate(basis, x)), np.asarray(paper_phi(x)), rtol=1e-12)
