"""Bit rounding of stored floats (io/_quantize.py): the error bound, and what it costs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from phalanx.io._quantize import MANTISSA_BITS, bitround, bits_for_tolerance

FINITE = st.floats(min_value=-1e300, max_value=1e300, allow_nan=False, allow_subnormal=False)


@given(x=FINITE, nsb=st.integers(1, MANTISSA_BITS))
def test_relative_error_is_at_most_half_a_unit_of_the_kept_bits(x, nsb):
    y = bitround(np.array([x]), nsb)[0]
    assert abs(y - x) <= 2.0 ** -(nsb + 1) * abs(x)
    assert np.sign(y) == np.sign(x)


@given(x=FINITE, nsb=st.integers(1, MANTISSA_BITS - 1))
def test_dropped_bits_are_zero_and_rounding_is_idempotent(x, nsb):
    y = bitround(np.array([x]), nsb)
    dropped = (np.uint64(1) << np.uint64(MANTISSA_BITS - nsb)) - np.uint64(1)
    assert int(y.view(np.uint64)[0] & dropped) == 0
    np.testing.assert_array_equal(bitround(y, nsb), y)


def test_nan_inf_and_every_bit_kept_are_unchanged():
    x = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, 1.0 / 3.0])
    np.testing.assert_array_equal(bitround(x, 10)[:5], x[:5])
    assert bitround(x, MANTISSA_BITS)[5] == 1.0 / 3.0
    assert bitround(x, 10)[5] != 1.0 / 3.0
    assert bitround(x, 10) is not x


def test_rounds_to_nearest():
    # 1 + 3/8 with 2 kept bits: 1.25 or 1.5 are the neighbours, 1.375 is a tie -> up (away)
    assert bitround(np.array([1.375]), 2)[0] == 1.5
    assert bitround(np.array([1.3]), 2)[0] == 1.25
    assert bitround(np.array([-1.3]), 2)[0] == -1.25
    assert bitround(np.array([1.9]), 2)[0] == 2.0  # the carry into the exponent


@pytest.mark.parametrize(("rtol", "bits"), [(1e-6, 27), (1e-8, 34), (1e-3, 17), (1e-14, 52)])
def test_bits_for_tolerance(rtol, bits):
    assert bits_for_tolerance(rtol) == bits
    assert 2.0 ** -(bits + 1) <= rtol / 100 or bits == MANTISSA_BITS


def test_out_of_range_bits_are_refused():
    with pytest.raises(ValueError, match=r"1\.\.52"):
        bitround(np.ones(2), 0)
