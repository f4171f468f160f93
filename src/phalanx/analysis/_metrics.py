"""Metrics: pure functions of a result Dataset (docs/results.md gives the formulas).

All window statistics use the samples with t_start <= t <= t_end (uniform sampling assumed, so
a mean over samples is the time average). `analysis_window` chooses the window of a run (the
paper's t >= 10 s, or the second half of a shorter run) or checks one given as "10:80".
"""

from __future__ import annotations

import math
import numbers
import warnings
from collections.abc import Hashable, Iterable
from typing import NamedTuple, cast

import numpy as np
import pandas as pd
import xarray as xr

from .._errors import ResultError
from .._warnings import caller_stacklevel

PAPER_T_START = 10.0  # [s] the paper's analysis window starts here (Section 4)
# Runs at least this long use the paper's window, shorter ones their second half: the two rules
# agree at 20 s, so the window moves continuously with the horizon.
PAPER_MIN_RUN = 2 * PAPER_T_START
# Welch segments are at least this long [s] (0.1 Hz bins, a tenth of the 1 Hz cutoff).
SPECTRUM_SEGMENT = 10.0
# A spectrum needs a window of at least this many periods of the cutoff: below it the Hann main
# lobe of a slow signal reaches past the cutoff (a 0.3 Hz sine shows up to 8 % "above 1 Hz" on
# 1.5 s, < 0.2 % on 2 s).
SPECTRUM_MIN_PERIODS = 2.0
# A spectral peak carrying less than this fraction of the power is rounding noise, not a tone.
PEAK_FLOOR = 1e-12
BAND, TAIL, CUTOFF = 0.05, 0.25, 1.0  # settling band [m, rad], ultimate-bound tail, HF cutoff [Hz]


class MetricWarning(UserWarning):
    """A metric the data cannot determine (NaN in the table): which one, for whom, and why."""


# ----------------------------------------------------------------- the analysis window


class Window(NamedTuple):
    """The analysis window t_start <= t <= t_end [s] and how it was chosen (for titles)."""

    t_start: float
    t_end: float
    description: str


WindowSpec = Window | tuple[float | None, float | None] | str | None


def run_span(ds: xr.Dataset) -> tuple[float, float]:
    """(first sample, requested end) [s]: a run that failed early keeps its scenario's span, so
    every run of one scenario gets the same default window."""
    t0, last = float(ds.time[0]), float(ds.time[-1])
    try:
        requested = float(ds.attrs.get("t_final", last))
    except (TypeError, ValueError):
        requested = last
    return t0, max(requested, last)


def default_window(t0: float, t1: float) -> Window:
    """The paper's t >= 10 s for a run of at least 20 s, the second half of a shorter one."""
    if t1 - t0 >= PAPER_MIN_RUN and t0 <= PAPER_T_START:
        return Window(PAPER_T_START, t1, f"t >= {PAPER_T_START:g} s (the paper's window)")
    mid = t0 + (t1 - t0) / 2
    return Window(mid, t1, f"t in [{mid:g}, {t1:g}] s (second half of a {t1 - t0:g} s run)")


def _window_error(shown: str, why: str, t0: float, t1: float) -> ResultError:
    return ResultError(
        f"analysis window {shown}: {why} (the run spans t in [{t0:g}, {t1:g}] s; give "
        "START:END, START: or :END in seconds, e.g. 10:80)"
    )


def _bound(x: object, shown: str, t0: float, t1: float) -> float | None:
    """One end of a window as a float (None: open), or the error naming the window."""
    if x is None or (isinstance(x, str) and not x.strip()):
        return None
    if isinstance(x, str):
        try:
            return float(x)
        except ValueError:
            raise _window_error(shown, f"{x.strip()!r} is not a number", t0, t1) from None
    if isinstance(x, bool) or not isinstance(x, numbers.Real):
        raise _window_error(shown, f"{x!r} is not a number", t0, t1)
    return float(x)


def _ends(window: object, shown: str, t0: float, t1: float) -> tuple[float | None, float | None]:
    if isinstance(window, str):
        parts = window.split(":")
        if len(parts) != 2:
            raise _window_error(shown, "not of the form START:END", t0, t1)
    elif isinstance(window, tuple | list) and len(window) == 2:
        parts = list(window)
    else:
        raise _window_error(shown, "not a (start, end) pair or a 'START:END' string", t0, t1)
    return _bound(parts[0], shown, t0, t1), _bound(parts[1], shown, t0, t1)


def analysis_window(ds: xr.Dataset, window: WindowSpec = None) -> Window:
    """The window the tracking and chattering metrics of `ds` use.

    None: the paper's t >= 10 s for a run of at least 20 s, otherwise its second half. A
    (t0, t1) pair or a "t0:t1" string (either end may be left out: "10:", ":80", (10, None))
    must lie inside the run, t0 < t1; anything else raises ResultError naming the window and
    the run's span (run_span). A Window is returned as it is."""
    if isinstance(window, Window):
        return window
    return window_in_span(*run_span(ds), window)


def window_in_span(t0: float, t1: float, window: WindowSpec = None) -> Window:
    """analysis_window for a run spanning [t0, t1] s, e.g. a scenario not yet simulated
    (t0 = 0, t1 = sim.t_final): a bad window is refused before anything runs."""
    if isinstance(window, Window):
        return window
    if window is None:
        return default_window(t0, t1)
    shown = repr(window) if not isinstance(window, str) else f"'{window}'"
    start, end = _ends(window, shown, t0, t1)
    a = t0 if start is None else start
    b = t1 if end is None else end
    tol = 1e-9 * max(1.0, abs(t1))
    if not (math.isfinite(a) and math.isfinite(b)):
        raise _window_error(shown, "its ends must be finite", t0, t1)
    if a < t0 - tol or b > t1 + tol or a >= t1 or b <= t0:
        raise _window_error(shown, "outside the run", t0, t1)
    if a >= b:
        raise _window_error(shown, "its start must come before its end", t0, t1)
    if start is None and end is None:
        return Window(a, b, f"t in [{a:g}, {b:g}] s (the whole run)")
    return Window(a, b, f"t >= {a:g} s" if end is None else f"t in [{a:g}, {b:g}] s")


def resolve_window(ds: xr.Dataset, t_start: float | None, window: WindowSpec) -> Window:
    """`window` (analysis_window), or t >= t_start as the older `t_start` argument meant it:
    not checked against the run, so an empty window gives NaN (as sweeps expect)."""
    if t_start is not None and window is not None:
        raise TypeError("give the analysis window as window= or t_start=, not both")
    if t_start is None:
        return analysis_window(ds, window)
    return Window(float(t_start), run_span(ds)[1], f"t >= {float(t_start):g} s")


def _up_to(ds: xr.Dataset, win: Window) -> xr.Dataset:
    """The run cut at the window's end: "over the whole run" means up to t_end."""
    return ds if win.t_end >= float(ds.time[-1]) else ds.sel(time=slice(None, win.t_end))


# ----------------------------------------------------------------- elementary statistics


def followers(ds: xr.Dataset) -> xr.Dataset:
    """The follower robots only (the root leader has no formation errors)."""
    return ds.sel(robot=ds.robot[ds.leader >= 0])


def within(da: xr.DataArray, t_start: float = 0.0, t_end: float | None = None) -> xr.DataArray:
    """The samples with t_start <= t <= t_end."""
    return da.sel(time=slice(t_start, t_end))


def _abs(da: xr.DataArray) -> xr.DataArray:
    """np.abs of a DataArray, a DataArray (xarray's __array_ufunc__; numpy's stubs say ndarray)."""
    return cast(xr.DataArray, np.abs(da))


def _empty(w: xr.DataArray, keep: list[Hashable]) -> xr.DataArray:
    """NaN per kept dim: the statistic of an empty window (a run shorter than the window)."""
    return xr.DataArray(
        np.full([w.sizes[d] for d in keep], np.nan), dims=keep, coords={d: w[d] for d in keep}
    )


def rms(da: xr.DataArray, t_start: float = 0.0, t_end: float | None = None) -> xr.DataArray:
    """sqrt(mean over the window of da^2), per remaining dim (NaN for an empty window)."""
    w = within(da, t_start, t_end)
    if w.sizes["time"] == 0:
        return _empty(w, [d for d in w.dims if d != "time"])
    return cast(xr.DataArray, np.sqrt((w**2).mean("time")))


def peak(da: xr.DataArray, t_start: float = 0.0, t_end: float | None = None) -> xr.DataArray:
    """max over the window of |da| (and over every dim but robot; NaN for an empty window)."""
    w = _abs(within(da, t_start, t_end))
    if w.sizes["time"] == 0:
        return _empty(w, ["robot"])
    other = [d for d in w.dims if d != "robot"]
    return w.max(other)


def wheel_torque_name(ds: xr.Dataset) -> str:
    """The variable the torque metrics read: what reached the wheels (`tau_applied`, after the
    torque limit and the motor lag) where the run recorded it, the command `tau` otherwise
    (no actuators: the two are the same)."""
    return "tau_applied" if "tau_applied" in ds.data_vars else "tau"


def formation_table(
    ds: xr.Dataset, t_start: float | None = None, *, window: WindowSpec = None
) -> xr.Dataset:
    """Per follower: RMS and max |e1|, |e2| over the analysis window (analysis_window; or
    t >= t_start), and peak |tau| over the run up to the window's end (of the torque that
    reached the wheels: wheel_torque_name; attrs["torque"])."""
    win = resolve_window(ds, t_start, window)
    f = followers(_up_to(ds, win))
    tau = f[wheel_torque_name(ds)]
    table = xr.Dataset(
        {
            "rms_e1": rms(f.e1, win.t_start),
            "max_e1": peak(f.e1, win.t_start),
            "rms_e2": rms(f.e2, win.t_start),
            "max_e2": peak(f.e2, win.t_start),
            "peak_tau": peak(tau),
        }
    )
    return table.assign_attrs(torque=wheel_torque_name(ds))


# ----------------------------------------------------------------- comparison metrics
# Integrals use the trapezoidal rule over the window's samples; every function keeps all dims
# but `time` (and the ones it documents as reduced). Formulas: docs/results.md, "Metrics".


def _integrate(da: xr.DataArray) -> xr.DataArray:
    """Trapezoidal integral over time (0 for a single sample; NaN for an empty window)."""
    if da.sizes["time"] == 0:
        return _empty(da, [d for d in da.dims if d != "time"])
    if da.sizes["time"] == 1:
        return (da * 0.0).isel(time=0, drop=True)
    return da.integrate("time")


def iae(da: xr.DataArray, t_start: float = 0.0, t_end: float | None = None) -> xr.DataArray:
    """Integral of absolute error: int_W |e(t)| dt."""
    return _integrate(_abs(within(da, t_start, t_end)))


def itae(da: xr.DataArray, t_start: float = 0.0, t_end: float | None = None) -> xr.DataArray:
    """Integral of time-weighted absolute error: int_W t |e(t)| dt (t the absolute run time)."""
    w = _abs(within(da, t_start, t_end))
    return _integrate(w * w.time)


def settling_time(
    da: xr.DataArray,
    band: float,
    t_start: float = 0.0,
    t_end: float | None = None,
    hold: float = 0.0,
) -> xr.DataArray:
    """First time after which |e| stays <= band up to the end of the window: the sample time
    after the last sample outside the band; the window's first sample time if none is
    outside. NaN (not settled) if the last sample is outside, or if the error has not stayed
    in the band for at least `hold` seconds before the end of the window (an error that keeps
    leaving the band is not "settled at 79.7 s" of an 80 s run)."""
    w = _abs(within(da, t_start, t_end))
    if w.sizes["time"] == 0:
        return _empty(w, [d for d in w.dims if d != "time"])
    t = w.time.values
    outside = (w > band).transpose("time", ...).values
    n = len(t)
    # index of the last sample outside the band (-1: none)
    last = np.where(outside.any(0), n - 1 - np.argmax(outside[::-1], axis=0), -1)
    idx = last + 1
    ts = np.where(idx < n, t[np.minimum(idx, n - 1)], np.nan)
    ts = np.where(t[-1] - ts >= hold - 1e-12, ts, np.nan)
    rest = [d for d in w.dims if d != "time"]
    return xr.DataArray(ts, dims=rest, coords={d: w[d] for d in rest})


def ultimate_bound(da: xr.DataArray, tail: float = 0.25) -> xr.DataArray:
    """Steady-state ultimate bound: max |e| over the last `tail` fraction of the run,
    t >= t_last - tail (t_last - t_0)."""
    t0, t1 = float(da.time[0]), float(da.time[-1])
    w = _abs(within(da, t1 - tail * (t1 - t0)))
    return w.max("time")


def control_effort(
    tau: xr.DataArray, t_start: float = 0.0, t_end: float | None = None
) -> xr.DataArray:
    """int_W |tau(t)|^2 dt = int_W (tau_right^2 + tau_left^2) dt  [N^2 m^2 s]."""
    # skipna=False: a follower without torque (velocity-driven plant) has no effort, not 0
    return _integrate((within(tau, t_start, t_end) ** 2).sum("wheel", skipna=False))


def total_variation_rate(
    da: xr.DataArray, t_start: float = 0.0, t_end: float | None = None, dim: str = "wheel"
) -> xr.DataArray:
    """Chattering as total variation per second: (1/|W|) sum_k sum_dim |x(t_{k+1}) - x(t_k)|,
    |W| the window length. A smooth signal of amplitude A and frequency f gives 4 A f per
    component; a chattering one a multiple of it."""
    w = within(da, t_start, t_end)
    if w.sizes["time"] < 2:
        return _empty(w, [d for d in w.dims if d not in ("time", dim)])
    tv = _abs(w.diff("time"))
    if dim in tv.dims:
        tv = tv.sum(dim, skipna=False)  # NaN (no such signal) stays NaN
    return tv.sum("time", skipna=False) / (float(w.time[-1]) - float(w.time[0]))


# ----------------------------------------------------------------- spectra (Welch)


def spectrum_problem(times: np.ndarray, cutoff: float) -> str | None:
    """Why samples at `times` cannot tell power below `cutoff` [Hz] from power above it
    (None: they can)."""
    n = len(times)
    if n < 4:
        return f"{n} sample{'s' if n != 1 else ''} in the window, too few for a spectrum"
    length = float(times[-1] - times[0])
    need = SPECTRUM_MIN_PERIODS / cutoff
    if length < need - 1e-9:
        return (
            f"window {length:g} s too short for a spectrum below {cutoff:g} Hz "
            f"(needs at least {need:g} s)"
        )
    rate = 1.0 / float(np.median(np.diff(times)))
    if rate <= 2 * cutoff:
        return f"sampled at {rate:g} Hz: no frequency above {cutoff:g} Hz to see"
    return None


def segment_samples(n: int, rate: float) -> int:
    """Samples per Welch segment: the window cut into K >= 1 half-overlapping segments of at
    least SPECTRUM_SEGMENT seconds that tile it (so 10-15 s each); a window shorter than
    1.5 SPECTRUM_SEGMENT is one segment, a single Hann periodogram."""
    k = max(1, int(2 * n / (rate * SPECTRUM_SEGMENT)) - 1)
    return min(n, (2 * n) // (k + 1))


def welch(x: np.ndarray, rate: float, nseg: int) -> tuple[np.ndarray, np.ndarray]:
    """(frequencies [Hz], one-sided power spectral density [units^2/Hz]) of `x` along its last
    axis by Welch's method: periodic Hann segments of `nseg` samples, half-overlapping (the
    samples after the last whole segment left out), no detrending, the segments' periodograms
    averaged. scipy.signal.welch(x, rate, "hann", nseg, nseg // 2, detrend=False) to rounding
    (tests/analysis); written out because importing scipy.signal costs a run 0.5-1 s."""
    step = nseg - nseg // 2
    n_segments = (x.shape[-1] - nseg) // step + 1
    window = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(nseg) / nseg)
    starts = step * np.arange(n_segments)
    segments = x[..., starts[:, None] + np.arange(nseg)]  # (..., segment, nseg)
    power = np.abs(np.fft.rfft(segments * window, axis=-1)) ** 2 / (rate * np.sum(window**2))
    power[..., 1 : (nseg + 1) // 2] *= 2.0  # one-sided: every bin but 0 and Nyquist twice
    return np.fft.rfftfreq(nseg, 1.0 / rate), power.mean(-2)


def _spectrum(w: xr.DataArray, rest: list[Hashable], dim: str | None):
    """(frequencies [Hz], power spectral density of `w` [units^2/Hz] summed over `dim`, an
    array (*rest, freq)): Welch's method on the signal less its mean over the window, Hann
    segments (segment_samples), half-overlapping.

    The Hann taper keeps a slow signal over a non-integer number of periods from leaking
    above the cutoff (a raw FFT's rectangular window does); the overlapping segments let every
    part of a long window count about equally (one Hann window over it all would hide what
    happens near its ends). Only the window's mean is removed, not a trend per segment: slow
    control action is low-frequency power, and a ramp with a small ripple is not chattering."""
    x = w.transpose(*rest, *([dim] if dim in w.dims else []), "time").values
    rate = 1.0 / float(np.median(np.diff(w.time.values)))
    nseg = segment_samples(x.shape[-1], rate)
    freqs, psd = welch(x - x.mean(-1, keepdims=True), rate, nseg)
    if dim in w.dims:
        psd = psd.sum(-2)
    return freqs, psd


def _above(freqs: np.ndarray, cutoff: float) -> np.ndarray:
    """The bins above the cutoff; a bin at the cutoff (10 x 0.1 Hz = 1.0000000000002) is not."""
    return freqs > cutoff * (1 + 1e-9)


def high_frequency_fraction(
    da: xr.DataArray,
    cutoff: float = 1.0,
    t_start: float = 0.0,
    t_end: float | None = None,
    dim: str | None = "wheel",
) -> xr.DataArray:
    """Fraction of the signal's power (mean removed, summed over `dim`) at frequencies above
    `cutoff` [Hz]: sum_{f > cutoff} P(f) / sum_f P(f), P the Welch density over the window
    (_spectrum). 0 for a signal slower than the cutoff (and for a constant one), -> 1 for
    chattering. NaN where the window cannot tell (spectrum_problem) or the signal is NaN."""
    w = within(da, t_start, t_end)
    rest = [d for d in w.dims if d not in ("time", dim)]
    if spectrum_problem(w.time.values, cutoff) is not None:
        return _empty(w, rest)
    freqs, psd = _spectrum(w, rest, dim)
    above = _above(freqs, cutoff)
    if not above.any():  # an odd segment at just over twice the cutoff
        return _empty(w, rest)
    total = psd.sum(-1)
    high = psd[..., above].sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(total > 0, high / total, np.where(total == 0, 0.0, np.nan))
    return xr.DataArray(frac, dims=rest, coords={d: w[d] for d in rest})


def _refined_peak(freqs: np.ndarray, power: np.ndarray, k: np.ndarray) -> np.ndarray:
    """The frequency of the peak at bin k, refined between bins by a parabola through the log
    power of bins k-1, k, k+1 (a Hann peak is close to a Gaussian, a parabola in log)."""
    inner = (k > 0) & (k < len(freqs) - 1)
    km, kp = np.clip(k - 1, 0, None), np.clip(k + 1, None, len(freqs) - 1)
    trio = np.stack([np.take_along_axis(power, i[..., None], -1)[..., 0] for i in (km, k, kp)])
    with np.errstate(divide="ignore", invalid="ignore"):
        y0, y1, y2 = np.log(trio)
        shift = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
    ok = inner & np.isfinite(shift) & (trio > 0).all(0)
    return freqs[k] + np.where(ok, np.clip(shift, -0.5, 0.5), 0.0) * (freqs[1] - freqs[0])


def dominant_frequency(
    da: xr.DataArray,
    cutoff: float = 1.0,
    t_start: float = 0.0,
    t_end: float | None = None,
    dim: str | None = "wheel",
) -> xr.DataArray:
    """Frequency [Hz] of the largest peak (local maximum) of the Welch spectrum above `cutoff`
    (where chattering lives), refined between bins (_refined_peak). NaN where the window
    cannot tell (spectrum_problem), the signal is NaN, or no peak lies above the cutoff (the
    spectrum only falls off past it: a bin just above the cutoff would say nothing)."""
    w = within(da, t_start, t_end)
    rest = [d for d in w.dims if d not in ("time", dim)]
    if spectrum_problem(w.time.values, cutoff) is not None:
        return _empty(w, rest)
    freqs, power = _spectrum(w, rest, dim)
    p = np.nan_to_num(power, nan=-1.0)
    left = np.concatenate([np.full_like(p[..., :1], np.inf), p[..., :-1]], -1)
    right = np.concatenate([p[..., 1:], np.full_like(p[..., :1], -np.inf)], -1)
    floor = PEAK_FLOOR * np.nansum(power, -1, keepdims=True)
    peaks = np.where((p > left) & (p >= right) & _above(freqs, cutoff) & (p > floor), p, -1.0)
    k = np.argmax(peaks, axis=-1)
    f = np.where(peaks.max(-1) > 0, _refined_peak(freqs, power, k), np.nan)
    return xr.DataArray(f, dims=rest, coords={d: w[d] for d in rest})


# ----------------------------------------------------------------- attack-bound estimates


def attack_bound(ds: xr.Dataset, var: str) -> xr.DataArray:
    """The true attack bound of eq. (5) on a link: max over the run of |attack_v| or
    |attack_w| (`var`), per robot."""
    return _abs(ds[var]).max("time")


def estimate_ratio(ds: xr.Dataset, channel: str = "v") -> xr.DataArray:
    """max_t a_hat(t) / max_t |a(t)|: how far the secure controller's attack-bound estimate of
    eq. (18) overshoots the true bound (1 = exact; NaN without an estimate or an attack)."""
    est = ds[f"a_hat_{'v' if channel == 'v' else 'w'}"].max("time")
    bound = attack_bound(ds, f"attack_{'v' if channel == 'v' else 'w'}")
    return est / bound.where(bound > 0)


def final_estimate_ratio(ds: xr.Dataset, channel: str = "v", tail: float = 0.25) -> xr.DataArray:
    """max of a_hat over the last `tail` of the run / max_t |a(t)|: where the estimate has
    settled against the true bound (the peak of estimate_ratio may be the initial transient)."""
    name = "v" if channel == "v" else "w"
    first, last = float(ds.time[0]), float(ds.time[-1])
    est = within(ds[f"a_hat_{name}"], last - tail * (last - first)).max("time")
    bound = attack_bound(ds, f"attack_{name}")
    return est / bound.where(bound > 0)


COMPARISON_COLUMNS = {
    # name: (label, unit)
    "rms_e1": ("RMS |e1|", "m"),
    "iae_e1": ("IAE e1", "m s"),
    "itae_e1": ("ITAE e1", "m s^2"),
    "peak_e1": ("peak |e1|", "m"),
    "rms_e2": ("RMS |e2|", "rad"),
    "iae_e2": ("IAE e2", "rad s"),
    "itae_e2": ("ITAE e2", "rad s^2"),
    "peak_e2": ("peak |e2|", "rad"),
    "settle_e1": ("settling e1", "s"),
    "settle_e2": ("settling e2", "s"),
    "ub_e1": ("ult. bound e1", "m"),
    "ub_e2": ("ult. bound e2", "rad"),
    "effort": ("effort", "N^2 m^2 s"),
    "peak_tau": ("peak |tau|", "N m"),
    "tv_tau": ("TV(tau)/s", "N m/s"),
    "hf_tau": ("HF power tau", "1"),
    "f_tau": ("f_dom tau", "Hz"),
    "hf_omega": ("HF power omega", "1"),
    "a_hat_v_max": ("max a_hat_v", "m/s"),
    "a_v_bound": ("max |a_v|", "m/s"),
    "a_hat_v_ratio": ("a_hat_v / bound", "1"),
    "a_hat_v_ratio_end": ("a_hat_v / bound, last quarter", "1"),
    "a_hat_w_max": ("max a_hat_w", "rad/s"),
    "a_w_bound": ("max |a_w|", "rad/s"),
    "a_hat_w_ratio": ("a_hat_w / bound", "1"),
    "a_hat_w_ratio_end": ("a_hat_w / bound, last quarter", "1"),
}


def comparison_table(
    ds: xr.Dataset,
    t_start: float | None = None,
    band: float = BAND,
    tail: float = TAIL,
    cutoff: float = CUTOFF,
    *,
    window: WindowSpec = None,
) -> xr.Dataset:
    """Every comparison metric per follower (docs/results.md, "Metrics").

    Tracking (rms, iae, itae, peak of e1, e2) and chattering (tv, hf, f_dom) over the analysis
    window (analysis_window: the paper's t >= 10 s, or the second half of a shorter run; or
    t >= t_start); the rest over the run up to the window's end: settling times to
    |e| <= band (NaN unless the error then stays in the band for at least the last `tail` of
    the run), ultimate bounds over the last `tail`, effort and peak torque, attack-bound
    estimates. The window is in attrs (t_start, t_end, window)."""
    win = resolve_window(ds, t_start, window)
    run = _up_to(ds, win)
    f = followers(run)
    t0 = win.t_start
    out = {}
    for e in ("e1", "e2"):
        out[f"rms_{e}"] = rms(f[e], t0)
        out[f"iae_{e}"] = iae(f[e], t0)
        out[f"itae_{e}"] = itae(f[e], t0)
        out[f"peak_{e}"] = peak(f[e], t0)
    first, last = float(run.time[0]), float(run.time[-1])
    for e in ("e1", "e2"):
        out[f"settle_{e}"] = settling_time(f[e], band, hold=tail * (last - first))
    for e in ("e1", "e2"):
        out[f"ub_{e}"] = ultimate_bound(f[e], tail)
    tau = f[wheel_torque_name(ds)]
    out["effort"] = control_effort(tau)
    out["peak_tau"] = peak(tau)
    out["tv_tau"] = total_variation_rate(tau, t0)
    out["hf_tau"] = high_frequency_fraction(tau, cutoff, t0)
    out["f_tau"] = dominant_frequency(tau, cutoff, t0)
    out["hf_omega"] = high_frequency_fraction(f.omega, cutoff, t0, dim=None)
    for ch, a in (("v", "v"), ("w", "w")):
        out[f"a_hat_{ch}_max"] = f[f"a_hat_{ch}"].max("time")
        out[f"a_{ch}_bound"] = attack_bound(f, f"attack_{a}")
        out[f"a_hat_{ch}_ratio"] = estimate_ratio(f, ch)
        out[f"a_hat_{ch}_ratio_end"] = final_estimate_ratio(f, ch, tail)
    table = xr.Dataset(
        {k: v.drop_vars([c for c in v.coords if c != "robot"]) for k, v in out.items()}
    )
    for k, (label, unit) in COMPARISON_COLUMNS.items():
        table[k].attrs.update(long_name=label, units=unit)
    table.attrs.update(
        t_start=win.t_start, t_end=win.t_end, window=win.description, band=band, tail=tail,
        cutoff=cutoff, torque=wheel_torque_name(ds),
    )  # fmt: skip
    return table


FORMATION_COLUMNS = ("rms_e1", "max_e1", "rms_e2", "max_e2", "peak_tau")
# Every per-follower metric a sweep can keep: formation_table's, then comparison_table's others.
# (peak_e1 and peak_e2 are max_e1 and max_e2 under a second name: left out.)
RUN_METRICS = (
    *FORMATION_COLUMNS,
    *(k for k in COMPARISON_COLUMNS if k not in (*FORMATION_COLUMNS, "peak_e1", "peak_e2")),
)


def run_metrics(
    ds: xr.Dataset,
    names: tuple[str, ...],
    t_start: float | None = None,
    *,
    window: WindowSpec = None,
) -> xr.Dataset:
    """The per-follower metrics `names` (any of RUN_METRICS) of one run, each over the window
    its definition gives: the analysis window `window` (or t >= t_start, what a sweep's
    metrics_t_start asks for; neither: the run's default window) for the errors' RMS, max,
    IAE, ITAE and the chattering metrics; the run up to the window's end for peak_tau,
    effort, settling times, ultimate bounds and the attack estimates (comparison_table's
    docstring).
    comparison_table is computed only if one of its columns is asked for."""
    win = resolve_window(ds, t_start if window is None else None, window)
    table = formation_table(ds, window=win)
    extra = [n for n in names if n not in table]
    if extra:
        comparison = comparison_table(ds, window=win)
        table = table.assign({n: comparison[n] for n in extra})
    return table[list(names)]


def formation_summary(table: xr.Dataset) -> xr.Dataset:
    """Formation rows of a per-follower table: mean and max over the followers (NaN-aware; NaN
    where no follower has a value)."""
    with warnings.catch_warnings():  # an all-NaN column is a NaN row, said elsewhere
        warnings.simplefilter("ignore", RuntimeWarning)
        return xr.concat(
            [table.mean("robot", keep_attrs=True), table.max("robot", keep_attrs=True)],
            dim=xr.DataArray(["mean", "max"], dims="stat", name="stat"),
        )


UNITS = {
    **{k: unit for k, (_, unit) in COMPARISON_COLUMNS.items()},
    "max_e1": "m",
    "max_e2": "rad",
}


# ----------------------------------------------------------------- why a metric is NaN

SPECTRAL = ("hf_tau", "f_tau", "hf_omega")
WINDOWED = (
    *(f"{s}_{e}" for e in ("e1", "e2") for s in ("rms", "max", "iae", "itae", "peak")),
    "tv_tau",
    *SPECTRAL,
)


def _source(name: str, ds: xr.Dataset) -> str:
    """The result variable of `ds` a metric is computed from."""
    for e in ("e1", "e2"):
        if name.endswith(e):
            return e
    if name == "hf_omega":
        return "omega"
    if name.startswith("a_hat_"):
        return name[:7]  # a_hat_v, a_hat_w
    if name.endswith("_bound"):
        return f"attack_{name[2]}"
    return wheel_torque_name(ds)


def why_nan(
    name: str,
    ds: xr.Dataset,
    robot: int,
    window: Window,
    *,
    band: float = BAND,
    tail: float = TAIL,
    cutoff: float = CUTOFF,
) -> str | None:
    """Why metric `name` of follower `robot` of run `ds` (over `window`) is NaN; None when NaN
    is its value: the quantity does not exist (no torque on a velocity-driven plant, no
    estimate in this controller, no attack on the link, no spectral peak above the cutoff)."""
    run = _up_to(ds, window)
    sig = run[_source(name, ds)].sel(robot=robot)
    data = within(sig, window.t_start) if name in WINDOWED else sig
    if data.sizes["time"] == 0:
        ends = float(sig.time[-1])
        return f"no samples in the window {window.description}: the data ends at {ends:g} s"
    if bool(data.isnull().all()):
        return None
    if (name.endswith("_ratio") or name.endswith("_ratio_end")) and not float(
        attack_bound(run, f"attack_{name[6]}").sel(robot=robot)
    ) > 0:
        return None
    if name in SPECTRAL:
        problem = spectrum_problem(data.time.values, cutoff)
        if problem is not None or name == "f_tau":
            return problem
    if name.startswith("settle_"):
        unit = "m" if name.endswith("e1") else "rad"
        return (
            f"never settles: |{name[-2:]}| <= {band:g} {unit} does not hold over the last "
            f"{tail:.0%} of the run"
        )
    if name == "tv_tau" and data.sizes["time"] < 2:
        return "fewer than 2 samples in the window"
    return "NaN samples in its window (a diverged or failed run)"


def _who(robots: tuple[int, ...], every: int) -> str:
    if len(robots) == every and every > 1:
        return "every follower"
    return f"robot{'s' if len(robots) > 1 else ''} {', '.join(map(str, robots))}"


def undetermined(table: xr.Dataset, ds: xr.Dataset, window: Window) -> list[str]:
    """One message per reason a metric of `table` (one run, per follower) is NaN, naming the
    metrics and followers: "settle_e1 of robot 3: never settles: ...". Legitimate NaNs
    (why_nan) are left out."""
    settings = {k: float(table.attrs.get(k, v)) for k, v in (("band", BAND), ("tail", TAIL),
                                                           ("cutoff", CUTOFF))}  # fmt: skip
    reasons: dict[str, dict[str, list[int]]] = {}
    for name in table.data_vars:
        values = table[name]
        for robot in values.robot.values[np.isnan(values.values)]:
            why = why_nan(str(name), ds, int(robot), window, **settings)
            if why is not None:
                reasons.setdefault(why, {}).setdefault(str(name), []).append(int(robot))
    every = table.sizes["robot"]
    out = []
    for why, per_metric in reasons.items():
        groups: dict[tuple[int, ...], list[str]] = {}
        for name, robots in per_metric.items():
            groups.setdefault(tuple(robots), []).append(name)
        for who, names in groups.items():
            out.append(f"{', '.join(names)} of {_who(who, every)}: {why}")
    return out


def warn(messages: Iterable[str], prefix: str = "") -> None:
    """Emit each message as a MetricWarning, pointing at the user's line that called phalanx."""
    level = caller_stacklevel()
    for m in messages:
        warnings.warn(prefix + m, MetricWarning, stacklevel=level)


def metrics(ds: xr.Dataset, t_start: float | None = None, *, window: WindowSpec = None):
    """Every per-follower metric of a result (RUN_METRICS, docs/results.md "Metrics"): one row
    per follower, indexed by robot id, its leader first.

    Tracking and chattering metrics over the analysis window `window`: None (default) for the
    paper's t >= 10 s on a run of at least 20 s and the second half of a shorter run, a
    (t0, t1) pair or a "t0:t1" string ("10:80", "10:", ":80"); a bad window raises ResultError.
    `t_start` (the older argument) means t >= t_start, unchecked. The rest over the run up to
    the window's end. `df.attrs`: "units" per column, "window" (a Window: t_start, t_end,
    description for a title), "warnings" (the messages of the MetricWarnings emitted, one per
    reason a metric is NaN), "torque" (the variable the torque metrics read: wheel_torque_name).
    """
    win = resolve_window(ds, t_start, window)
    table = run_metrics(ds, RUN_METRICS, window=win)
    table.attrs.update(band=BAND, tail=TAIL, cutoff=CUTOFF)
    messages = undetermined(table, ds, win)
    warn(messages)
    df: pd.DataFrame = table.to_dataframe()[list(RUN_METRICS)]
    df.index = df.index.astype(int)
    df.insert(0, "leader", [int(ds.leader.sel(robot=r)) for r in df.index])
    df.attrs.update(
        units={k: UNITS[k] for k in RUN_METRICS}, t_start=win.t_start, window=win,
        warnings=messages, torque=wheel_torque_name(ds),
    )  # fmt: skip
    return df
