"""The tables and the report of a comparison (`phalanx compare`): pure functions of the result
Datasets of one scenario run once per controller.

    metrics_frame   one row per (controller, follower) and per (controller, mean/max)
    findings        the measured findings paragraph of report.md
    report_markdown report.md: findings, formation and per-follower tables, figure links

Every sentence of the findings is built from the data and the resolved scenario of the runs
(ds.attrs["scenario"]): a claim the data cannot support is said to be undetermined, and no
number is printed that is not finite.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from ._metrics import (
    COMPARISON_COLUMNS,
    CUTOFF,
    SPECTRUM_MIN_PERIODS,
    Window,
    WindowSpec,
    comparison_table,
    formation_summary,
    high_frequency_fraction,
    resolve_window,
    undetermined,
    warn,
    why_nan,
)

CHATTER_THRESHOLD = 0.1  # HF power fraction of tau above which a follower is said to chatter
# an estimate within this factor of the true bound "matches" it; beyond, it over/undershoots
MATCH = 1.05

# the columns of the printed / report tables (all are in metrics.csv)
SUMMARY_COLUMNS = ("rms_e1", "rms_e2", "peak_e1", "peak_e2", "settle_e1", "settle_e2",
                   "ub_e1", "ub_e2", "effort", "peak_tau", "tv_tau", "hf_tau", "a_hat_v_ratio",
                   "a_hat_w_ratio")  # fmt: skip


def metrics_frame(
    results: Mapping[str, xr.Dataset],
    t_start: float | None = None,
    *,
    window: WindowSpec = None,
    **kwargs,
) -> pd.DataFrame:
    """One row per (controller, follower) and per (controller, "mean"/"max" over followers);
    columns: controller, robot (str), status, window_start, window_end [s], then every metric
    of `comparison_table` (kwargs: band, tail, cutoff) over the analysis window (`window`, as
    for `metrics`; or t >= t_start). Emits a MetricWarning per reason a metric is NaN
    (prefixed with the controller when there are several); attrs: "window" (the first
    run's Window), "warnings" (those messages)."""
    frames, messages = [], []
    first: Window | None = None
    for name, ds in results.items():
        win = resolve_window(ds, t_start, window)
        first = first or win
        table = comparison_table(ds, window=win, **kwargs)
        prefix = f"{name}: " if len(results) > 1 else ""
        messages += [prefix + m for m in undetermined(table, ds, win)]
        per = table.to_dataframe().reset_index()
        per["robot"] = per["robot"].astype(int).astype(str)
        summ = (
            formation_summary(table).to_dataframe().reset_index().rename(columns={"stat": "robot"})
        )
        df = pd.concat([per, summ], ignore_index=True)
        df.insert(0, "controller", name)
        df.insert(2, "status", ds.attrs.get("status", "ok"))
        df.insert(3, "window_start", win.t_start)
        df.insert(4, "window_end", win.t_end)
        frames.append(df)
    warn(messages)
    frame = pd.concat(frames, ignore_index=True)
    frame.attrs.update(window=first, warnings=messages)
    return frame


def fmt(x) -> str:
    """A table cell: "-" for a missing value, about 3-4 significant digits otherwise (small
    values in exponent form, so that 6.5e-05 m does not print as 0.0001)."""
    if isinstance(x, str):
        return x
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    ax = abs(x)
    if 0 < ax < 1e-3:
        return f"{x:.2e}"
    if ax >= 1e4:
        return f"{x:.3g}"
    if ax >= 100:
        return f"{x:.0f}"
    if ax >= 1:
        return f"{x:.2f}"
    return f"{x:.4f}"


def column_label(col: str, markdown: bool = False) -> str:
    """The column's label with its unit, "RMS |e1| [m]"; a ratio or fraction (unit "1") is
    labelled as such, "HF power tau [1]"."""
    label, unit = COMPARISON_COLUMNS[col]
    text = f"{label} [{unit}]"
    return text.replace("|", "\\|") if markdown else text


def markdown_table(df: pd.DataFrame, columns: Sequence[str], keys=("controller", "robot")) -> str:
    head = [*keys, *(column_label(c, markdown=True) for c in columns)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for _, row in df.iterrows():
        cells = [str(row[k]) for k in keys] + [fmt(row[c]) for c in columns]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ----------------------------------------------------------------- findings: wording helpers


def _finite(values) -> np.ndarray:
    a = np.asarray(values, dtype=float).ravel()
    return a[np.isfinite(a)]


def _num(x: float, unit: str = "") -> str:
    """A finite number as the tables print it, with its unit."""
    return fmt(float(x)) + (f" {unit}" if unit else "")


def _span(values, unit: str = "") -> str | None:
    """The finite values as a range "a-b unit", as one value "a unit" when both ends print
    alike, None when there are none."""
    a = _finite(values)
    if not a.size:
        return None
    lo, hi = fmt(float(a.min())), fmt(float(a.max()))
    text = lo if lo == hi else f"{lo}-{hi}"
    return text + (f" {unit}" if unit else "")


def _pct(x: float) -> str:
    p = 100 * float(x)
    return f"{p:.0f} %" if p >= 10 else f"{p:.1f} %" if p >= 1 else f"{p:.2g} %"


def _scenario(ds: xr.Dataset) -> dict:
    """The resolved scenario of a run ({} if the result does not carry a readable one)."""
    try:
        return tomllib.loads(str(ds.attrs.get("scenario", "")))
    except tomllib.TOMLDecodeError:
        return {}


def _value(x) -> str:
    return f"[{', '.join(map(_value, x))}]" if isinstance(x, list) else f"{x:g}"


def _gains(ds: xr.Dataset) -> str:
    """How the secure design's gains of this run relate to the paper's (Section 4, the
    defaults of SecureSpec): "the paper's gains", "k1 = 10, gamma_v = 1 (the paper's: 5, 5)",
    "" when the controller is not of the secure family or the scenario is unknown."""
    from ..scenario._controllers import SECURE_GAINS, SecureSpec

    data = _scenario(ds)
    table = data.get("controller", {})
    if not data or table.get("kind", "secure") not in ("secure", "dsc-rbfn"):
        return ""
    paper = SecureSpec().model_dump(exclude_none=True)
    changed = [k for k in (*SECURE_GAINS, "filter_time") if k in table and table[k] != paper[k]]
    parts = []
    if changed:
        mine = ", ".join(f"{k} = {_value(table[k])}" for k in changed)
        parts.append(f"{mine} (the paper's: {', '.join(_value(paper[k]) for k in changed)})")
    if table.get("rbf", paper["rbf"]) != paper["rbf"]:
        parts.append("another RBF layout than the paper's")
    own = [str(r["id"]) for r in data.get("robots", []) if r.get("controller")]
    if own:
        parts.append(f"own gains on robots {', '.join(own)}")
    return "; ".join(parts) or "the paper's gains"


def _has_estimates(rows: pd.DataFrame) -> bool:
    """Whether a controller adapts attack-bound estimates (secure: yes; dsc-rbfn holds them
    at 0; baselines have none, NaN)."""
    est = _finite(pd.concat([rows.a_hat_v_max, rows.a_hat_w_max]))
    return bool(est.size) and bool((est > 0).any())


def _estimate_clause(rows: pd.DataFrame, ch: str) -> str:
    """One channel (v or w) of the attack-bound estimates against the true bound."""
    unit, sym = ("m/s", "v") if ch == "v" else ("rad/s", "omega")
    est = _span(rows[f"a_hat_{ch}_max"], unit)
    attacked = rows[rows[f"a_{ch}_bound"] > 0]
    if not len(attacked):
        if est is None:
            return f"a_hat_{ch} is not available"
        return (
            f"max a_hat_{ch} = {est}, but no {sym} link is attacked, so how it compares with "
            "an attack bound is undetermined"
        )
    ratios = _finite(attacked[f"a_hat_{ch}_ratio"])
    bound = _span(attacked[f"a_{ch}_bound"], unit)
    if not ratios.size:
        return f"the true {sym} attack bound is {bound}; a_hat_{ch} is undetermined"
    if (ratios > MATCH).all():
        verb = "overshoots"
    elif (ratios < 1 / MATCH).all():
        verb = "stays below"
    elif ((ratios >= 1 / MATCH) & (ratios <= MATCH)).all():
        verb = "matches"
    else:
        verb = "differs from"
    only = f" on the {len(attacked)} attacked links" if len(attacked) < len(rows) else ""
    return (
        f"a_hat_{ch} {verb} the true attack bound{only}: max a_hat_{ch} = "
        f"{_span(attacked[f'a_hat_{ch}_max'], unit)} against max|a_{ch}| = {bound} "
        f"({_span(ratios)} x)"
    )


def _estimate_sentence(name: str, ds: xr.Dataset, rows: pd.DataFrame) -> str:
    if not _has_estimates(rows):
        return ""
    gains = _gains(ds)
    head = f"{name} with {gains}" if gains else name
    clauses = [_estimate_clause(rows, "v"), _estimate_clause(rows, "w")]
    return f"Attack-bound estimates of {head}: " + "; ".join(clauses) + "."


def _spectral_reason(ds: xr.Dataset, rows: pd.DataFrame, win: Window) -> str:
    """Why no follower's HF torque power is known (its first follower's reason)."""
    for robot in rows.robot.astype(int):
        why = why_nan("hf_tau", ds, robot, win)
        if why is not None:
            return why
    return "no follower's torque is available (velocity-driven plants)"


def _chatter_item(ds: xr.Dataset, r: pd.Series, win: Window) -> str:
    """What the torque of one chattering follower does over the window."""
    w = ds.sel(robot=int(r.robot), time=slice(win.t_start, win.t_end))
    tau, omega = w.tau.transpose("time", ...).values, _finite(w.omega.values)
    parts = [_pct(r.hf_tau)]
    if np.isfinite(r.f_tau):
        parts.append(f"peak at {r.f_tau:.2f} Hz")
    variance = float(np.nansum(np.nanvar(tau, axis=0)))
    if np.isfinite(variance) and variance > 0:
        parts.append(f"RMS {_num(np.sqrt(r.hf_tau * variance), 'N m')} above {CUTOFF:g} Hz")
    if np.isfinite(r.tv_tau):
        parts.append(f"total variation {_num(r.tv_tau, 'N m/s')}")
    if _finite(tau).size:
        parts.append(f"tau in [{fmt(np.nanmin(tau))}, {fmt(np.nanmax(tau))}] N m")
    if omega.size:
        parts.append(f"omega in [{fmt(omega.min())}, {fmt(omega.max())}] rad/s")
    return f"follower {r.robot} ({', '.join(parts)})"


def _persistence(ds: xr.Dataset, robot: int, win: Window) -> tuple[bool, str]:
    """(whether it chatters, where): the HF torque power of one follower in each half of the
    window against CHATTER_THRESHOLD, so that one transient is not called an oscillation; a
    window too short to halve (each half needs a spectrum) cannot tell the two apart."""
    a, b = win.t_start, min(win.t_end, float(ds.time[-1]))
    need = 2 * SPECTRUM_MIN_PERIODS / CUTOFF
    if b - a < need - 1e-9:
        return False, (
            f"over {b - a:g} s of data, too short to tell a sustained oscillation from a "
            f"transient (needs {need:g} s)"
        )
    tau = ds.tau.sel(robot=[robot])
    mid = (a + b) / 2
    halves = [float(high_frequency_fraction(tau, CUTOFF, t0, t1).item())
              for t0, t1 in ((a, mid), (mid, b))]  # fmt: skip
    above = [h > CHATTER_THRESHOLD for h in halves]
    if all(above):
        return True, "in both halves of the window"
    if not any(above):
        return False, "in neither half of the window alone: a transient"
    on, off = ((a, mid), (mid, b)) if above[0] else ((mid, b), (a, mid))
    return True, f"in t in [{on[0]:g}, {on[1]:g}] s, not in [{off[0]:g}, {off[1]:g}] s"


def _chatter_clause(name: str, ds: xr.Dataset, rows: pd.DataFrame, win: Window) -> str:
    hf = rows.hf_tau.astype(float)
    known = rows[np.isfinite(hf)]
    if not len(known):
        return f"{name}: undetermined, {_spectral_reason(ds, rows, win)}"
    unknown = [str(r) for r in rows.robot[~np.isfinite(hf)]]
    note = f", undetermined for robots {', '.join(unknown)}" if unknown else ""
    chat: list[str] = []
    unsure: list[str] = []
    for _, r in known[known.hf_tau > CHATTER_THRESHOLD].iterrows():
        sustained, where = _persistence(ds, int(r.robot), win)
        (chat if sustained else unsure).append(f"{_chatter_item(ds, r, win)} {where}")
    quiet = known[known.hf_tau <= CHATTER_THRESHOLD]
    parts = [", ".join(chat)] if chat else []
    if unsure:
        parts.append("undetermined for " + ", ".join(unsure))
    if len(quiet):
        tv = _finite(quiet.tv_tau)
        most = f"at most {_pct(quiet.hf_tau.max())}" + (
            f" and {_num(tv.max(), 'N m/s')}" if tv.size else ""
        )
        parts.append(f"the other followers {most}" if parts else f"none ({most})")
    return f"{name}: " + ", ".join(parts) + note


def _chatter_sentence(results: Mapping[str, xr.Dataset], per: pd.DataFrame, win: Window) -> str:
    """Which followers chatter (HF torque power above CHATTER_THRESHOLD over the window), per
    controller; "undetermined" where the window cannot resolve the spectrum."""
    clauses = [
        _chatter_clause(name, ds, per[per.controller == name], win) for name, ds in results.items()
    ]
    return (
        f"Chattering (more than {_pct(CHATTER_THRESHOLD)} of the torque power above "
        f"{CUTOFF:g} Hz over the window): " + "; ".join(clauses) + "."
    )


def _ratio(x: float, ref: float) -> str | None:
    if not (np.isfinite(x) and np.isfinite(ref)) or ref <= 0:
        return None
    return f"{x / ref:.2g} x"


def _error_sentence(results: Mapping[str, xr.Dataset], frame: pd.DataFrame, win: Window) -> str:
    """The formation errors per controller (mean over followers), against secure's when
    secure is one of them."""
    form = frame[frame.robot == "mean"].set_index("controller")
    ref = form.loc["secure"] if "secure" in form.index and len(form) > 1 else None
    items = []
    for name, r in form.iterrows():
        if not (np.isfinite(r.rms_e1) and np.isfinite(r.rms_e2)):
            ds = results[str(name)]
            rows = frame[(frame.controller == name) & ~frame.robot.isin(["mean", "max"])]
            robot = int(rows.robot.iloc[0])
            why = why_nan("rms_e1", ds, robot, win) or "not available"
            items.append(f"{name}: undetermined, {why}")
            continue
        txt = f"{name}: RMS e1 {_num(r.rms_e1, 'm')}, RMS e2 {_num(r.rms_e2, 'rad')}"
        if ref is not None and name != "secure":
            pair = [_ratio(r.rms_e1, ref.rms_e1), _ratio(r.rms_e2, ref.rms_e2)]
            if all(pair):
                txt += f" ({pair[0]} / {pair[1]} secure's)"
        ub = [x for x in (r.ub_e1, r.ub_e2) if np.isfinite(x)]
        if len(ub) == 2:
            txt += f", ultimate bounds {_num(r.ub_e1, 'm')} / {_num(r.ub_e2, 'rad')}"
        items.append(txt)
    return "Formation errors over the window, mean over followers: " + "; ".join(items) + "."


def _failure_sentences(results: Mapping[str, xr.Dataset]) -> list[str]:
    out = []
    for name, ds in results.items():
        if ds.attrs.get("status", "ok") == "ok":
            continue
        planned = ds.attrs.get("t_final")
        of = f" of {float(planned):g} s" if planned is not None else ""
        why = ds.attrs.get("failure") or "no reason recorded"
        out.append(
            f"The {name} run failed at t = {float(ds.time[-1]):g} s{of} ({why}); its metrics "
            "cover the samples up to then."
        )
    return out


def _scope(results: Mapping[str, xr.Dataset], win: Window) -> str:
    first = next(iter(results.values()))
    n = int((first.leader >= 0).sum())
    data = max(float(ds.time[-1]) for ds in results.values())
    return (
        f"{n} follower{'s' if n != 1 else ''}, {data:g} s of data; tracking "
        f"and chattering metrics over the window {win.description}."
    )


def findings(
    results: Mapping[str, xr.Dataset], frame: pd.DataFrame, window: WindowSpec = None
) -> str:
    """The measured findings paragraph of the report: numbers from `frame` (metrics_frame),
    the window from `window` (or frame.attrs["window"]), gains from each run's scenario."""
    first = next(iter(results.values()))
    win = resolve_window(first, None, window if window is not None else frame.attrs.get("window"))
    per = frame[~frame.robot.isin(["mean", "max"])]
    parts = [_scope(results, win)]
    parts += _failure_sentences(results)
    for name, ds in results.items():
        parts.append(_estimate_sentence(name, ds, per[per.controller == name]))
    parts.append(_chatter_sentence(results, per, win))
    parts.append(_error_sentence(results, frame, win))
    return " ".join(p for p in parts if p)


def report_markdown(
    scenario_name: str,
    results: Mapping[str, xr.Dataset],
    frame: pd.DataFrame,
    figures: Sequence[Path],
    text: str,
    window: Window,
) -> str:
    """report.md of a comparison: the findings, the formation and per-follower tables, the
    figures (linked by file name, beside the report)."""
    form = frame[frame.robot == "mean"]
    worst = frame[frame.robot == "max"]
    per = frame[~frame.robot.isin(["mean", "max"])]
    first = next(iter(results.values()))
    lines = [
        f"# Controller comparison: {scenario_name}",
        "",
        f"Same scenario, seed and attack realisation for every controller; "
        f"{float(first.time[-1]):g} s. Tracking and chattering metrics over "
        f"{window.description}; the others over the run up to t = {window.t_end:g} s: "
        "settling to |e| <= 0.05 (- : not settled, i.e. not inside the band over the last "
        "quarter of the run), ultimate bound = max |e| over the last quarter of the run, "
        "effort and peak torque. - in a table: not determined (see the findings) or not "
        "defined (no attack on the link, no estimate, no torque). Formulas: docs/results.md "
        "(Metrics). All metrics of every follower: `metrics.csv`.",
        "",
        "Runs: "
        + ", ".join(f"`{n}/result.nc` ({ds.attrs.get('status')})" for n, ds in results.items()),
        "",
        "## Findings",
        "",
        text,
        "",
        "## Formation (mean over followers)",
        "",
        markdown_table(form, SUMMARY_COLUMNS, keys=("controller",)),
        "",
        "## Formation (worst follower)",
        "",
        markdown_table(worst, SUMMARY_COLUMNS, keys=("controller",)),
        "",
        "## Per follower",
        "",
        markdown_table(per, SUMMARY_COLUMNS),
        "",
        "## Figures",
        "",
    ]
    lines += [f"![{p.stem}]({p.name})" for p in figures]
    return "\n".join(lines) + "\n"
