"""The tables and the report of a comparison (`phalanx compare`): pure functions of the result
Datasets of one scenario run once per controller.

    metrics_frame   one row per (controller, follower) and per (controller, mean/max)
    findings        the measured findings paragraph of report.md
    report_markdown report.md: findings, formation and per-follower tables, figure links
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import pandas as pd
import xarray as xr

from ._metrics import COMPARISON_COLUMNS, comparison_table, formation_summary

CHATTER_THRESHOLD = 0.1  # HF power fraction of tau above which a follower is said to chatter

# the columns of the printed / report tables (all are in metrics.csv)
SUMMARY_COLUMNS = ("rms_e1", "rms_e2", "peak_e1", "peak_e2", "settle_e1", "settle_e2",
                   "ub_e1", "ub_e2", "effort", "peak_tau", "tv_tau", "hf_tau", "a_hat_v_ratio",
                   "a_hat_w_ratio")  # fmt: skip


def metrics_frame(results: Mapping[str, xr.Dataset], **kwargs) -> pd.DataFrame:
    """One row per (controller, follower) and per (controller, "mean"/"max" over followers);
    columns: controller, robot (str), status, then every metric of `comparison_table`."""
    frames = []
    for name, ds in results.items():
        table = comparison_table(ds, **kwargs)
        per = table.to_dataframe().reset_index()
        per["robot"] = per["robot"].astype(int).astype(str)
        summ = (
            formation_summary(table).to_dataframe().reset_index().rename(columns={"stat": "robot"})
        )
        df = pd.concat([per, summ], ignore_index=True)
        df.insert(0, "controller", name)
        df.insert(2, "status", ds.attrs.get("status", "ok"))
        frames.append(df)
    return pd.concat(frames, ignore_index=True)


def fmt(x) -> str:
    if isinstance(x, str):
        return x
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    ax = abs(x)
    if ax >= 1e4:
        return f"{x:.3g}"
    if ax >= 100:
        return f"{x:.0f}"
    if ax >= 1:
        return f"{x:.2f}"
    return f"{x:.4f}"


def column_label(col: str, markdown: bool = False) -> str:
    label, unit = COMPARISON_COLUMNS[col]
    text = f"{label} [{unit}]" if unit != "1" else label
    return text.replace("|", "\\|") if markdown else text


def markdown_table(df: pd.DataFrame, columns: Sequence[str], keys=("controller", "robot")) -> str:
    head = [*keys, *(column_label(c, markdown=True) for c in columns)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for _, row in df.iterrows():
        cells = [str(row[k]) for k in keys] + [fmt(row[c]) for c in columns]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def findings(results: Mapping[str, xr.Dataset], frame: pd.DataFrame, t_start: float) -> str:
    """The measured findings paragraph of the report (numbers from `frame`)."""
    per = frame[~frame.robot.isin(["mean", "max"])]
    form = frame[frame.robot == "mean"].set_index("controller")
    parts = []
    if "secure" in results:
        s = per[per.controller == "secure"]
        parts.append(
            "With the paper's gains the secure controller's attack-bound estimates grow far "
            f"above the true attack bound: max a_hat_v = {s.a_hat_v_max.max():.2f} m/s "
            f"({s.a_hat_v_ratio.min():.1f}-{s.a_hat_v_ratio.max():.1f} x max|a_v| = "
            f"{s.a_v_bound.max():.2f}) and max a_hat_w = {s.a_hat_w_max.max():.2f} rad/s "
            f"({s.a_hat_w_ratio.max():.1f} x max|a_w| = {s.a_w_bound.max():.2f})."
        )
        ds = results["secure"]
        chat = s[s.hf_tau > CHATTER_THRESHOLD]
        calm = s[s.hf_tau <= CHATTER_THRESHOLD]
        if len(chat):
            items = []
            for _, r in chat.iterrows():
                w = ds.sel(robot=int(r.robot), time=slice(t_start, None))
                items.append(
                    f"follower {r.robot}: {100 * r.hf_tau:.0f} % of the torque power above 1 Hz, "
                    f"peak at {r.f_tau:.2f} Hz, torque total variation {r.tv_tau:.0f} N m/s, "
                    f"tau in [{float(w.tau.min()):.0f}, {float(w.tau.max()):.0f}] N m, "
                    f"omega in [{float(w.omega.min()):.2f}, {float(w.omega.max()):.2f}] rad/s"
                )
            calm_txt = (
                f" (the other followers: {100 * calm.hf_tau.max():.1f} % and at most "
                f"{calm.tv_tau.max():.0f} N m/s)"
                if len(calm)
                else ""
            )
            parts.append(
                f"They drive a bounded high-frequency oscillation (t >= {t_start:g} s) on "
                + "; ".join(items)
                + calm_txt
                + "."
            )
        elif s.hf_tau.isna().all():
            parts.append(
                "Whether a follower chatters is undetermined: the window after "
                f"t = {t_start:g} s is too short to resolve frequencies below 1 Hz."
            )
        else:
            parts.append(
                f"No follower chatters (HF torque power <= {100 * CHATTER_THRESHOLD:.0f} %, "
                f"max {100 * s.hf_tau.max():.1f} %)."
            )
        parts.append(
            f"The formation errors stay small: RMS e1 <= {s.rms_e1.max():.4f} m, RMS e2 <= "
            f"{s.rms_e2.max():.4f} rad, ultimate bounds {s.ub_e1.max():.4f} m / "
            f"{s.ub_e2.max():.4f} rad."
        )
    ref = "secure" if "secure" in form.index else None
    others = []
    for name, r in form.iterrows():
        if name == ref:
            continue
        txt = f"{name}: RMS e1 {r.rms_e1:.4f} m, RMS e2 {r.rms_e2:.4f} rad"
        if ref is not None and form.loc[ref].rms_e1 > 0:
            txt += (
                f" ({r.rms_e1 / form.loc[ref].rms_e1:.2g} x / "
                f"{r.rms_e2 / form.loc[ref].rms_e2:.2g} x secure)"
            )
        txt += f", HF torque power {100 * r.hf_tau:.1f} %"
        st = results[name].attrs.get("status", "ok")
        if st != "ok":
            txt += f" [run {st}: {results[name].attrs.get('failure', '')}]"
        others.append(txt)
    if others:
        parts.append(f"Mean over followers, t >= {t_start:g} s: " + "; ".join(others) + ".")
    return " ".join(parts)


def report_markdown(
    scenario_name: str,
    results: Mapping[str, xr.Dataset],
    frame: pd.DataFrame,
    figures: Sequence[Path],
    text: str,
    t_start: float,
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
        f"{float(first.time[-1]):g} s. Tracking and chattering metrics over t >= {t_start:g} s; "
        "settling to |e| <= 0.05 over the whole run (- : not settled, i.e. not inside the band "
        "over the last quarter of the run); ultimate bound = max |e| over the last "
        "quarter of the run; effort and peak torque over the whole run. Formulas: "
        "docs/results.md (Metrics). All metrics of every follower: `metrics.csv`.",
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
