"""The report of a sweep store: per grid cell the mean of every metric with its 95 % interval,
histograms of the fleet means, the drivers table, the failed runs, and every run as a point
that, clicked, shows its stored traces (or, where the store keeps none, its stored metrics) and
the `phalanx replay` command that reproduces it. Read with px.open_sweep / px.summarize_sweep;
nothing is re-simulated.
"""

from __future__ import annotations

import base64
import html
import shlex
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from ..sweep._summary import metrics_window
from ._page import figure_json, html_table, json_script, markup, render, with_unit
from ._run import provenance_html, section

TRACE_BUDGET = 1_000_000  # stored trace values embedded at most (~5 MB as float32 base64)
SWEEP_PROVENANCE = (
    ("name", "sweep"), ("description", "description"), ("sweep_source", "sweep file"),
    ("n_runs", "runs"), ("samples", "samples per cell"), ("seed", "seed"), ("paired", "paired"),
    ("metrics_window", "metrics window"), ("phalanx_version", "phalanx version"),
    ("git_commit", "git commit"), ("created", "created (UTC)"),
)  # fmt: skip
STATUS_COLOUR = {"ok": None, "failed": "#c62828", "invalid": "#ff8f00"}


def fleet_mean(values: np.ndarray) -> np.ndarray:
    """Mean over followers (last axis) of the finite values; NaN where none is (as summary)."""
    finite = np.isfinite(values)
    n = finite.sum(axis=-1)
    total = np.where(finite, values, 0.0).sum(axis=-1)
    return np.where(n > 0, total / np.maximum(n, 1), np.nan)


def _b64(values: np.ndarray) -> dict:
    """A float32 typed array as plotly.js reads it (`{dtype, bdata}`), for the drill-down."""
    data = np.ascontiguousarray(values, dtype="<f4").tobytes()
    return {"dtype": "f4", "bdata": base64.b64encode(data).decode("ascii")}


def _unit(ds: xr.Dataset, name: str) -> str:
    return str(ds[name].attrs.get("units", "")) if name in ds else ""


def cell_figure(table: pd.DataFrame, ds: xr.Dataset, metrics: list[str]):
    """Per metric, the cell means with their 95 % t intervals (fleet mean per run)."""
    from plotly.subplots import make_subplots  # type: ignore[import-untyped]

    fig = make_subplots(rows=len(metrics), cols=1, vertical_spacing=0.32 / max(len(metrics), 1),
                        subplot_titles=[with_unit(m, _unit(ds, m)) for m in metrics])  # fmt: skip
    for row, m in enumerate(metrics, start=1):
        rows = table[table.metric == m]
        mean = rows["mean"].to_numpy(float)
        custom = np.stack([rows.n, rows.failed, rows.runs, rows.ci95_low, rows.ci95_high], -1)
        fig.add_scatter(
            x=rows.grid.astype(str).tolist(), y=mean, mode="markers", row=row, col=1,
            marker={"size": 9, "color": "#1f77b4"}, name=m, showlegend=False,
            error_y={"type": "data", "symmetric": False,
                     "array": np.nan_to_num(rows.ci95_high.to_numpy(float) - mean),
                     "arrayminus": np.nan_to_num(mean - rows.ci95_low.to_numpy(float))},
            customdata=custom, meta={"panel": m},
            hovertemplate=f"%{{x}}<br>mean {m} = %{{y:.5g}} {_unit(ds, m)}<br>95 % CI "
            "[%{customdata[3]:.5g}, %{customdata[4]:.5g}]<br>n = %{customdata[0]} ok of "
            "%{customdata[2]} (%{customdata[1]} failed)<extra></extra>",
        )  # fmt: skip
        fig.update_yaxes(title_text=_unit(ds, m), row=row, col=1)
    fig.update_layout(height=max(260, 230 * len(metrics)), template="plotly_white",
                      margin={"l": 70, "r": 20, "t": 40, "b": 40})  # fmt: skip
    return fig


def histogram_figure(ds: xr.Dataset, metrics: list[str], labels: list[str]):
    """Per metric, histograms of the fleet mean over the ok runs, one per grid cell."""
    from plotly.subplots import make_subplots

    ok = ds.status.values == "ok"
    cols = min(len(metrics), 2)
    rows = -(-len(metrics) // cols)
    fig = make_subplots(rows=rows, cols=cols,
                        subplot_titles=[with_unit(m, _unit(ds, m)) + ", fleet mean"
                                        for m in metrics])  # fmt: skip
    colours = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2")
    for i, m in enumerate(metrics):
        values = fleet_mean(ds[m].values)
        for cell, label in enumerate(labels):
            v = values[(ds.cell.values == cell) & ok]
            fig.add_histogram(
                x=v[np.isfinite(v)], name=label, legendgroup=label, showlegend=i == 0,
                marker_color=colours[cell % len(colours)], opacity=0.65, meta={"panel": m},
                hovertemplate=f"{label}<br>{m} in %{{x}} {_unit(ds, m)}<br>%{{y}} runs"
                "<extra></extra>", row=i // cols + 1, col=i % cols + 1,
            )  # fmt: skip
    fig.update_layout(barmode="overlay", template="plotly_white", height=300 * rows,
                      margin={"l": 60, "r": 20, "t": 40, "b": 40})  # fmt: skip
    return fig


def runs_figure(ds: xr.Dataset, metric: str, labels: list[str]):
    """Every completed run as a point (fleet mean of `metric` against the run index), coloured by
    cell; failed and invalid runs as crosses at the bottom. Click one for its details."""
    import plotly.graph_objects as go  # type: ignore[import-untyped]

    fig = go.Figure()
    values = fleet_mean(ds[metric].values)
    status = ds.status.values.astype(str)
    runs = ds.run.values.astype(int)
    finite = values[np.isfinite(values)]
    floor = float(finite.min()) if finite.size else 0.0
    for cell, label in enumerate(labels):
        sel = (ds.cell.values == cell) & (status == "ok")
        fig.add_scatter(
            x=runs[sel], y=values[sel], mode="markers", name=label, customdata=runs[sel],
            marker={"size": 8}, meta={"role": "runs", "cell": label},
            hovertemplate=f"run %{{customdata}} ({label})<br>{metric} = %{{y:.5g}} "
            f"{_unit(ds, metric)}<br>click for its data<extra></extra>",
        )  # fmt: skip
    bad = status != "ok"
    if bad.any():
        y = np.where(np.isfinite(values[bad]), values[bad], floor)
        fig.add_scatter(
            x=runs[bad], y=y, mode="markers", name="failed / invalid", customdata=runs[bad],
            marker={"symbol": "x", "size": 11, "color": [STATUS_COLOUR.get(s) or "#000"
                                                          for s in status[bad]]},
            text=[html.escape(str(e)) for e in ds.error.values[bad]],
            meta={"role": "failed"},
            hovertemplate="run %{customdata}: %{text}<br>click for its data<extra></extra>",
        )  # fmt: skip
    fig.update_layout(
        height=380, template="plotly_white", hovermode="closest", clickmode="event",
        xaxis={"title": {"text": "run"}},
        yaxis={"title": {"text": with_unit(f"{metric}, fleet mean", _unit(ds, metric))}},
        margin={"l": 70, "r": 20, "t": 20, "b": 40},
    )  # fmt: skip
    return fig


def _trace_vars(ds: xr.Dataset) -> list[str]:
    return [str(v)[6:] for v in ds.data_vars if str(v).startswith("trace_")]


def drill_down(ds: xr.Dataset, store: str, metrics: list[str]) -> tuple[dict, str]:
    """(page data, note): per run its status, error, overrides, stored metrics per follower,
    the replay command and, within TRACE_BUDGET, its stored traces as float32 arrays."""
    follower_ids = [int(f) for f in ds.follower.values] if "follower" in ds.dims else []
    tvars = _trace_vars(ds)
    runs = ds.run.values.astype(int)
    per_run = len(tvars) * len(follower_ids) * ds.sizes.get("trace_time", 0)
    with_traces = set(runs.tolist())
    note = ""
    if tvars and per_run * len(runs) > TRACE_BUDGET:
        keep = max(1, TRACE_BUDGET // per_run)
        failed = runs[ds.status.values != "ok"].tolist()
        spread = runs[:: max(1, -(-len(runs) // keep))].tolist()
        with_traces = set(list(dict.fromkeys(failed + spread))[:keep])
        note = (f"The page embeds the stored traces of {len(with_traces)} of {len(runs)} runs "
                f"(the failed ones first, then evenly spread) to stay mailable; replay any "
                "other run for its full series.")  # fmt: skip
    labels = list(ds.attrs.get("cell_labels") or ["all"])
    folder = Path(store)
    data_runs = {}
    for i, run in enumerate(runs):
        overrides = [str(o) for o in np.atleast_1d(ds.overrides.values[i]) if str(o)]
        entry = {
            "status": str(ds.status.values[i]), "error": str(ds.error.values[i]),
            "cell": labels[int(ds.cell.values[i])] if labels else "", "overrides": overrides,
            "sample": int(ds["sample"].values[i]) if "sample" in ds.coords else 0,
            "metrics": {m: ds[m].values[i].tolist() for m in metrics},
            "command": "phalanx replay " + shlex.quote(store) + f" {run} --out "
            + shlex.quote(str(folder.parent / f"{folder.stem}-run-{run}")),
            "traces": None,
        }  # fmt: skip
        if tvars and run in with_traces:
            entry["traces"] = [
                {"style": f"{v}:{f}", "y": _b64(ds[f"trace_{v}"].values[i, :, j])}
                for v in tvars for j, f in enumerate(follower_ids)
            ]  # fmt: skip
        data_runs[str(run)] = entry
    styles, layout = _trace_styles(ds, tvars, follower_ids)
    payload = {
        "kind": "sweep", "runs": data_runs, "follower_ids": follower_ids,
        "metrics": [{"name": m, "label": with_unit(m, _unit(ds, m))} for m in metrics],
        "trace_time": ds.trace_time.values.tolist() if "trace_time" in ds.dims else [],
        "trace_styles": styles, "trace_layout": layout,
    }  # fmt: skip
    return payload, note


def _trace_styles(ds: xr.Dataset, tvars: list[str], followers: list[int]) -> tuple[dict, dict]:
    """Plotly trace attributes per (variable, follower) and the drill-down layout (one panel per
    variable on a shared time axis), so the page's code only adds the arrays."""
    colours = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2")
    styles = {}
    n = max(len(tvars), 1)
    gap = 0.08
    h = (1 - gap * (n - 1)) / n
    layout: dict = {"height": 200 + 170 * n, "hovermode": "closest",
                    "margin": {"l": 70, "r": 20, "t": 30, "b": 40}, "annotations": []}  # fmt: skip
    for k, v in enumerate(tvars):
        unit = _unit(ds, f"trace_{v}")
        axis = "" if k == 0 else str(k + 1)
        top = 1 - k * (h + gap)
        layout[f"yaxis{axis}"] = {"domain": [top - h, top], "title": {"text": unit},
                                  "anchor": "x", "zeroline": True}  # fmt: skip
        layout["annotations"].append({"text": with_unit(v, unit), "xref": "paper", "x": 0,
                                      "yref": "paper", "y": top, "yanchor": "bottom",
                                      "showarrow": False, "xanchor": "left"})  # fmt: skip
        for j, f in enumerate(followers):
            styles[f"{v}:{f}"] = {
                "type": "scatter", "mode": "lines", "name": f"robot {f}: {v}",
                "xaxis": "x", "yaxis": f"y{axis}", "legendgroup": f"robot {f}",
                "showlegend": k == 0, "line": {"color": colours[j % len(colours)]},
                "meta": {"panel": v, "robot": f},
                "hovertemplate": f"robot {f}<br>t = %{{x:.3f}} s<br>{v} = %{{y:.5g}} {unit}"
                "<extra></extra>",
            }  # fmt: skip
    layout["xaxis"] = {"title": {"text": "t [s]"}, "anchor": f"y{'' if n == 1 else n}"}
    return styles, layout


def _drivers_html(summary) -> str:
    strong = summary.strongest
    cols = ["grid", "metric", "follower", "input", "measure", "value", "n", "p_value"]
    if strong is None or strong.empty:
        return '<p class="note">No random input is a significant driver of any metric.</p>'
    recs = [dict(zip(strong.columns, r, strict=True)) for r in strong.itertuples(index=False)]
    table = html_table(recs, cols, None, "drivers-table", ["value", "p_value"])
    return '<div class="scroll">' + table + "</div>"


def sweep_report(path: Path, out: Path, source: str) -> Path:
    import phalanx as px

    ds = px.open_sweep(path)
    summary = px.summarize_sweep(path)
    attrs = ds.attrs
    metrics = [m for m in attrs.get("metrics", []) if m in ds]
    labels = list(attrs.get("cell_labels") or ["all"])
    figures, sections = {}, []
    n_failed = int((ds.status.values != "ok").sum()) if ds.sizes.get("run") else 0
    if not ds.sizes.get("run"):
        sections.append(section("empty", "No runs yet", paragraphs=[
            "The store holds no completed run; run or resume the sweep first."]))  # fmt: skip
        payload, note = {"kind": "sweep", "runs": {}, "metrics": []}, ""
    else:
        table = summary.table
        figures["cells"] = figure_json(cell_figure(table, ds, metrics))
        hist = [m for m in metrics if np.isfinite(fleet_mean(ds[m].values)).any()]
        if hist:
            figures["histograms"] = figure_json(histogram_figure(ds, hist, labels))
        first = next((m for m in metrics if np.isfinite(fleet_mean(ds[m].values)).any()),
                     metrics[0] if metrics else None)  # fmt: skip
        payload, note = drill_down(ds, source, metrics)
        recs = [dict(zip(table.columns, r, strict=True)) for r in table.itertuples(index=False)]
        num = ["mean", "ci95_low", "ci95_high", "failure_rate"]
        keys = ["grid", "metric", "unit", "runs", "failed", "n", *num]
        summary_table = '<div class="scroll">' + html_table(recs, keys, None, "summary", num)
        summary_table += "</div>"
        sections.append(section(
            "cells", "Per grid cell: mean and 95 % confidence interval", figures=["cells"],
            paragraphs=["Of the fleet mean per run over the ok runs; Student-t interval "
                        "mean ± t(0.975, n−1) s/√n (as phalanx summary)."],
            details=[{"summary": "the table", "html": markup(summary_table)}]))  # fmt: skip
        if hist:
            sections.append(section("hist", "Histograms", figures=["histograms"]))
        if first is not None:
            figures["runs"] = figure_json(runs_figure(ds, first, labels))
            sections.append(section(
                "runs", "Runs: click one", figures=["runs"], after=markup(_detail_html(ds)),
                paragraphs=[f"Each point is a run ({first}, fleet mean). Click it, or give its "
                            "number, for its stored data and the command that replays it with "
                            "its full time series.", *([note] if note else [])]))  # fmt: skip
        sections.append(section("drivers", "Drivers", html=markup(_drivers_html(summary)),
                                paragraphs=list(summary.notes), note=True))  # fmt: skip
        if n_failed:
            recs = [dict(zip(summary.failures.columns, r, strict=True))
                    for r in summary.failures.itertuples(index=False)]  # fmt: skip
            failed_table = html_table(recs, ["run", "error"], None, "failures-table")
            sections.append(section(
                "failures", f"Failed runs ({n_failed})",
                html=markup('<div class="scroll">' + failed_table + "</div>")))  # fmt: skip
    sections.append(
        section(
            "scenario",
            "Sweep file and base scenario",
            details=[
                {"summary": "the sweep file", "text": attrs.get("sweep_file", "")},
                {"summary": "the resolved base scenario", "text": attrs.get("base_scenario", "")},
            ],
        )
    )
    shown = {**attrs, "metrics_window": metrics_window(attrs)}
    sections.append(section("provenance", "Provenance",
                            html=markup(provenance_html(shown, SWEEP_PROVENANCE))))  # fmt: skip
    done = ds.sizes.get("run", 0)
    failures = []
    if n_failed:
        failures.append(
            {
                "title": f"{n_failed} of {done} runs did not complete.",
                "text": "Click a cross in 'Runs' or see 'Failed runs' for where and why.",
            }
        )
    return render(
        out, kind="sweep", figures=figures, sections=sections, failures=failures,
        title=f"{attrs.get('name', 'sweep')}: sweep report",
        subtitle=f"{done} of {attrs.get('n_runs', done)} runs in {len(labels)} cell(s); "
        f"from {source}", created=attrs.get("created", ""),
        data_json=markup(json_script(payload)),
    )  # fmt: skip


def _detail_html(ds: xr.Dataset) -> str:
    runs = ds.run.values.astype(int)
    heads = "".join(f"<th>robot {int(f)}</th>" for f in ds.follower.values)
    return (
        '<p><label>run <input id="run-pick" type="number" min="0" '
        f'max="{int(runs.max())}" step="1"></label></p>'
        '<div id="run-detail"><p><strong class="run-title">no run selected</strong></p>'
        '<p class="run-error" style="color:#b71c1c"></p>'
        '<p>replay: <code class="cmd run-command"></code></p>'
        '<p class="note">overrides: <span class="run-overrides"></span></p>'
        f'<table class="data run-metrics"><thead><tr><th>metric</th>{heads}</tr></thead>'
        "<tbody></tbody></table>"
        '<div class="plot" id="run-traces" style="display:none"></div></div>'
    )
