"""The metrics' Welch spectrum (analysis/_metrics.py: welch) is scipy.signal.welch with the
options it names, to rounding, for any length, segment and rate."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from phalanx.analysis._metrics import welch


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(8, 3000),
    fraction=st.floats(0.05, 1.0),
    rate=st.sampled_from([10.0, 100.0, 1000.0]),
    seed=st.integers(0, 2**31 - 1),
)
def test_welch_is_scipy_s(n, fraction, rate, seed):
    x = np.random.default_rng(seed).normal(size=(3, 2, n))
    nseg = max(4, int(fraction * n))
    freqs, psd = welch(x, rate, nseg)
    want_f, want = signal.welch(x, fs=rate, window="hann", nperseg=nseg, noverlap=nseg // 2,
                                detrend=False, axis=-1)  # fmt: skip
    np.testing.assert_allclose(freqs, want_f, rtol=1e-13)
    np.testing.assert_allclose(psd, want, rtol=1e-10, atol=1e-14 * float(np.max(want)))
