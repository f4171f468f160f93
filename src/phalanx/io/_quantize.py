"""Lossy compression of result files by bit rounding, as CF 1.11 section 8.4 describes it.

A float64 carries 52 mantissa bits, but a run's numbers are only as good as the solver's
relative tolerance (rtol = 1e-6 keeps about 20 bits). Rounding each value to the nearest
number with `nsb` significant mantissa bits zeroes the trailing bits, which zlib then
stores in almost nothing; the relative error is at most 2**-(nsb + 1). The default keeps
seven bits (a factor 128) more than the tolerance can vouch for.
"""

from __future__ import annotations

import math

import numpy as np

MANTISSA_BITS = 52  # of a float64: nsb = 52 keeps every bit (lossless)
MARGIN_BITS = 7  # kept beyond what the solver's rtol resolves: errors 2**7 = 128x below it


def bits_for_tolerance(rtol: float) -> int:
    """Significant bits that keep the rounding error `MARGIN_BITS` below `rtol`."""
    resolved = math.ceil(-math.log2(rtol)) if 0.0 < rtol < 1.0 else 0
    return min(MANTISSA_BITS, max(1, resolved + MARGIN_BITS))


def bitround(values: np.ndarray, nsb: int) -> np.ndarray:
    """`values` (float64) rounded to `nsb` significant mantissa bits, half away from zero;
    NaN and infinities unchanged. The result is a new array."""
    if not 1 <= nsb <= MANTISSA_BITS:
        raise ValueError(f"significant bits must be in 1..{MANTISSA_BITS}, got {nsb}")
    out = np.array(values, dtype=np.float64, copy=True)
    if nsb == MANTISSA_BITS:
        return out
    drop = np.uint64(MANTISSA_BITS - nsb)
    bits = out.view(np.uint64)
    finite = np.isfinite(out)
    half = np.uint64(1) << (drop - np.uint64(1))
    keep = ~((np.uint64(1) << drop) - np.uint64(1))
    # adding half of the dropped unit to the magnitude bits rounds it; a carry into the
    # exponent is the correct rounding up to the next power of two
    bits[finite] = (bits[finite] + half) & keep
    return out
