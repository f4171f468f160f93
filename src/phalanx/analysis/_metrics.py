"""Metrics: pure functions of a result Dataset (docs/results.md gives the formulas).

All window statistics use the samples with t_start <= t <= t_end (uniform sampling assumed, so
a mean over samples is the time average).
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import cast

import numpy as np
import pandas as pd
import xarray as xr


def followers(ds: xr.Dataset) -> xr.Dataset:
    """The follower robots only (the root leader has no formation errors)."""
    return ds.sel(robot=ds.robot[ds.leader >= 0])


def window(da: xr.DataArray, t_start: float = 0.0, t_end: float | None = None) -> xr.DataArray:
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
    w = window(da, t_start, t_end)
    if w.sizes["time"] == 0:
        return _empty(w, [d for d in w.dims if d != "time"])
    return cast(xr.DataArray, np.sqrt((w**2).mean("time")))


def peak(da: xr.DataArray, t_start: float = 0.0, t_end: float | None = None) -> xr.DataArray:
    """max over the window of |da| (and over every dim but robot; NaN for an empty window)."""
    w = _abs(window(da, t_start, t_end))
    if w.sizes["time"] == 0:
        return _empty(w, ["robot"])
    other = [d for d in w.dims if d != "robot"]
    return w.max(other)


def formation_table(ds: xr.Dataset, t_start: float = 10.0) -> xr.Dataset:
    """Per follower: RMS and max |e1|, |e2| over t >= t_start, and peak |tau| over the run."""
    f = followers(ds)
    return xr.Dataset(
        {
            "rms_e1": rms(f.e1, t_start),
            "max_e1": peak(f.e1, t_start),
            "rms_e2": rms(f.e2, t_start),
            "max_e2": peak(f.e2, t_start),
            "peak_tau": peak(f.tau),
        }
    )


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
    return _integrate(_abs(window(da, t_start, t_end)))


def itae(da: xr.DataArray, t_start: float = 0.0, t_end: float | None = None) -> xr.DataArray:
    """Integral of time-weighted absolute error: int_W t |e(t)| dt (t the absolute run time)."""
    w = _abs(window(da, t_start, t_end))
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
    w = _abs(window(da, t_start, t_end))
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
    w = _abs(window(da, t1 - tail * (t1 - t0)))
    return w.max("time")


def control_effort(
    tau: xr.DataArray, t_start: float = 0.0, t_end: float | None = None
) -> xr.DataArray:
    """int_W |tau(t)|^2 dt = int_W (tau_right^2 + tau_left^2) dt  [N^2 m^2 s]."""
    return _integrate((window(tau, t_start, t_end) ** 2).sum("wheel"))


def total_variation_rate(
    da: xr.DataArray, t_start: float = 0.0, t_end: float | None = None, dim: str = "wheel"
) -> xr.DataArray:
    """Chattering as total variation per second: (1/|W|) sum_k sum_dim |x(t_{k+1}) - x(t_k)|,
    |W| the window length. A smooth signal of amplitude A and frequency f gives 4 A f per
    component; a chattering one a multiple of it."""
    w = window(da, t_start, t_end)
    if w.sizes["time"] < 2:
        return _empty(w, [d for d in w.dims if d not in ("time", dim)])
    tv = _abs(w.diff("time"))
    if dim in tv.dims:
        tv = tv.sum(dim)
    return tv.sum("time") / (float(w.time[-1]) - float(w.time[0]))


def _spectrum(w: xr.DataArray, rest: list[Hashable], dim: str | None):
    """(frequencies [Hz], power per frequency of the windowed `w` summed over `dim`, as an
    array (*rest, freq))."""
    x = w.transpose(*rest, *([dim] if dim in w.dims else []), "time").values
    x = x - x.mean(-1, keepdims=True)
    dt = float(np.median(np.diff(w.time.values)))
    power = np.abs(np.fft.rfft(x, axis=-1)) ** 2
    if dim in w.dims:
        power = power.sum(-2)
    freqs = np.fft.rfftfreq(x.shape[-1], dt)
    return freqs, power


def high_frequency_fraction(
    da: xr.DataArray,
    cutoff: float = 1.0,
    t_start: float = 0.0,
    t_end: float | None = None,
    dim: str | None = "wheel",
) -> xr.DataArray:
    """Fraction of the signal's power (mean removed, summed over `dim`) at frequencies above
    `cutoff` [Hz]: sum_{f > cutoff} |X(f)|^2 / sum_{f > 0} |X(f)|^2, X the discrete Fourier
    transform over the window. 0 for a signal slower than the cutoff, -> 1 for chattering.
    NaN when the window cannot tell: shorter than 1/cutoff (its lowest frequency is already
    above the cutoff, the fraction would be 1 whatever the signal) or sampled at no more than
    twice the cutoff (no frequency above it, the fraction would be 0)."""
    w = window(da, t_start, t_end)
    rest = [d for d in w.dims if d not in ("time", dim)]
    if w.sizes["time"] < 4:
        return _empty(w, rest)
    freqs, power = _spectrum(w, rest, dim)
    if not ((freqs > 0) & (freqs <= cutoff)).any() or not (freqs > cutoff).any():
        return _empty(w, rest)
    total = power[..., freqs > 0].sum(-1)
    high = power[..., freqs > cutoff].sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(total > 0, high / total, 0.0)
    return xr.DataArray(frac, dims=rest, coords={d: w[d] for d in rest})


def dominant_frequency(
    da: xr.DataArray,
    cutoff: float = 1.0,
    t_start: float = 0.0,
    t_end: float | None = None,
    dim: str | None = "wheel",
) -> xr.DataArray:
    """Frequency [Hz] of the largest spectral peak above `cutoff` (where chattering lives)."""
    w = window(da, t_start, t_end)
    rest = [d for d in w.dims if d not in ("time", dim)]
    if w.sizes["time"] < 4:
        return _empty(w, rest)
    freqs, power = _spectrum(w, rest, dim)
    hi = freqs > cutoff
    if not hi.any():
        return _empty(w, rest)
    f = freqs[hi][np.argmax(power[..., hi], axis=-1)]
    return xr.DataArray(f, dims=rest, coords={d: w[d] for d in rest})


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
    "a_hat_w_max": ("max a_hat_w", "rad/s"),
    "a_w_bound": ("max |a_w|", "rad/s"),
    "a_hat_w_ratio": ("a_hat_w / bound", "1"),
}


def comparison_table(
    ds: xr.Dataset,
    t_start: float = 10.0,
    band: float = 0.05,
    tail: float = 0.25,
    cutoff: float = 1.0,
) -> xr.Dataset:
    """Every comparison metric per follower (docs/results.md, "Metrics").

    Tracking (rms, iae, itae, peak of e1, e2) and chattering (tv, hf, f_dom) over t >= t_start;
    settling times to |e| <= band over the whole run (NaN unless the error then stays in the
    band for at least the last `tail` of the run); ultimate bounds over the last `tail` of
    the run; effort and peak torque over the whole run; attack-bound estimates over the run."""
    f = followers(ds)
    out = {}
    for e in ("e1", "e2"):
        out[f"rms_{e}"] = rms(f[e], t_start)
        out[f"iae_{e}"] = iae(f[e], t_start)
        out[f"itae_{e}"] = itae(f[e], t_start)
        out[f"peak_{e}"] = peak(f[e], t_start)
    t0, t1 = float(ds.time[0]), float(ds.time[-1])
    for e in ("e1", "e2"):
        out[f"settle_{e}"] = settling_time(f[e], band, hold=tail * (t1 - t0))
    for e in ("e1", "e2"):
        out[f"ub_{e}"] = ultimate_bound(f[e], tail)
    out["effort"] = control_effort(f.tau)
    out["peak_tau"] = peak(f.tau)
    out["tv_tau"] = total_variation_rate(f.tau, t_start)
    out["hf_tau"] = high_frequency_fraction(f.tau, cutoff, t_start)
    out["f_tau"] = dominant_frequency(f.tau, cutoff, t_start)
    out["hf_omega"] = high_frequency_fraction(f.omega, cutoff, t_start, dim=None)
    for ch, a in (("v", "v"), ("w", "w")):
        out[f"a_hat_{ch}_max"] = f[f"a_hat_{ch}"].max("time")
        out[f"a_{ch}_bound"] = attack_bound(f, f"attack_{a}")
        out[f"a_hat_{ch}_ratio"] = estimate_ratio(f, ch)
    table = xr.Dataset(
        {k: v.drop_vars([c for c in v.coords if c != "robot"]) for k, v in out.items()}
    )
    for k, (label, unit) in COMPARISON_COLUMNS.items():
        table[k].attrs.update(long_name=label, units=unit)
    table.attrs.update(t_start=t_start, band=band, tail=tail, cutoff=cutoff)
    return table


FORMATION_COLUMNS = ("rms_e1", "max_e1", "rms_e2", "max_e2", "peak_tau")
# Every per-follower metric a sweep can keep: formation_table's, then comparison_table's others.
# (peak_e1 and peak_e2 are max_e1 and max_e2 under a second name: left out.)
RUN_METRICS = (
    *FORMATION_COLUMNS,
    *(k for k in COMPARISON_COLUMNS if k not in (*FORMATION_COLUMNS, "peak_e1", "peak_e2")),
)


def run_metrics(ds: xr.Dataset, names: tuple[str, ...], t_start: float = 10.0) -> xr.Dataset:
    """The per-follower metrics `names` (any of RUN_METRICS) of one run, each over the window
    its definition gives: t >= t_start for the errors' RMS, max, IAE, ITAE and the chattering
    metrics; the whole run for peak_tau, effort, settling times, ultimate bounds and the attack
    estimates (comparison_table's docstring). comparison_table is computed only if one of its
    columns is asked for."""
    table = formation_table(ds, t_start)
    extra = [n for n in names if n not in table]
    if extra:
        comparison = comparison_table(ds, t_start)
        table = table.assign({n: comparison[n] for n in extra})
    return table[list(names)]


def formation_summary(table: xr.Dataset) -> xr.Dataset:
    """Formation rows of a per-follower table: mean and max over the followers (NaN-aware)."""
    return xr.concat(
        [table.mean("robot", keep_attrs=True), table.max("robot", keep_attrs=True)],
        dim=xr.DataArray(["mean", "max"], dims="stat", name="stat"),
    )


UNITS = {
    **{k: unit for k, (_, unit) in COMPARISON_COLUMNS.items()},
    "max_e1": "m",
    "max_e2": "rad",
}


def metrics(ds: xr.Dataset, t_start: float = 10.0) -> pd.DataFrame:
    """Every per-follower metric of a result (RUN_METRICS, docs/results.md "Metrics"): one row
    per follower, indexed by robot id, its leader first. Tracking and chattering metrics over
    t >= t_start; `df.attrs["units"]` gives each column's unit."""
    table = run_metrics(ds, RUN_METRICS, t_start)
    df = table.to_dataframe()[list(RUN_METRICS)]
    df.index = df.index.astype(int)
    df.insert(0, "leader", [int(ds.leader.sel(robot=r)) for r in df.index])
    df.attrs.update(units={k: UNITS[k] for k in RUN_METRICS}, t_start=t_start)
    return df
