"""The report of a `phalanx detect` folder (detection.nc): per detector and attack kind the
detection probability, delay and false alarms, and the ROC curves with their AUC
(docs/detection.md)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import xarray as xr

from .._errors import ResultError
from ._page import figure_json, html_table, json_script, markup, render
from ._run import provenance_html, section

STUDY_PROVENANCE = (
    ("scenario", "scenario"), ("command", "command"),
    ("false_alarms_per_hour", "false alarms per hour (calibrated to)"),
    ("runs", "attack-free runs"), ("attack_runs", "runs per attack"),
    ("amplitude", "amplitude [m/s, rad/s]"), ("window", "detection window [s]"),
    ("onsets", "onsets [s]"),
)  # fmt: skip
COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")


def _open(folder: Path) -> xr.Dataset:
    try:
        return xr.load_dataset(folder / "detection.nc", engine="h5netcdf")
    except Exception as exc:  # h5netcdf/xarray: not NetCDF, or not ours
        why = f"{type(exc).__name__}: {exc}"
        raise ResultError(f"{str(folder / 'detection.nc')!r}: unreadable ({why})") from None


def roc_figure(ds: xr.Dataset) -> dict:
    """One panel per attack kind, a curve per detector (its AUC in the legend)."""
    attacks = [str(a) for a in ds.attack.values]
    cols = min(4, len(attacks))
    rows = math.ceil(len(attacks) / cols)
    data: list[dict] = []
    annotations: list[dict] = []
    layout: dict = {"height": 260 * rows, "margin": {"t": 40, "l": 50, "r": 10, "b": 40},
                    "legend": {"orientation": "h"}, "annotations": annotations}  # fmt: skip
    for i, name in enumerate(attacks):
        axis = "" if i == 0 else str(i + 1)
        r, c = divmod(i, cols)
        x0, y1 = c / cols, 1.0 - r / rows
        layout[f"xaxis{axis}"] = {
            "domain": [x0 + 0.04, x0 + 1 / cols - 0.02],
            "range": [0, 1],
            "anchor": f"y{axis}",
            "title": {"text": "P(false alarm)"},
        }
        layout[f"yaxis{axis}"] = {
            "domain": [y1 - 1 / rows + 0.1, y1 - 0.06],
            "range": [0, 1.02],
            "anchor": f"x{axis}",
            "title": {"text": "P(detect)"},
        }
        annotations.append(
            {
                "text": name,
                "showarrow": False,
                "xref": "paper",
                "yref": "paper",
                "x": x0 + 0.5 / cols,
                "y": y1 - 0.02,
            }
        )
        for d, det in enumerate(ds.detector.values):
            sel = ds.sel(detector=det, attack=name)
            x, y = sel.roc_false_alarm.values, sel.roc_detection.values
            order = np.lexsort((y, x))  # along the curve: ties in x in increasing y
            data.append({
                "type": "scatter", "mode": "lines+markers", "x": x[order].tolist(),
                "y": y[order].tolist(), "xaxis": f"x{axis}", "yaxis": f"y{axis}",
                "name": str(det), "legendgroup": str(det), "showlegend": i == 0,
                "line": {"color": COLOURS[d % len(COLOURS)]}, "marker": {"size": 3},
                "hovertemplate": f"{det}, AUC {float(sel.auc):.3f}<extra>{name}</extra>",
            })  # fmt: skip
        data.append({"type": "scatter", "mode": "lines", "x": [0, 1], "y": [0, 1],
                     "xaxis": f"x{axis}", "yaxis": f"y{axis}", "showlegend": False,
                     "line": {"color": "#bbbbbb", "dash": "dot", "width": 1},
                     "hoverinfo": "skip"})  # fmt: skip
    return {"data": data, "layout": layout}


def probability_figure(ds: xr.Dataset) -> dict:
    """Detection probability at the calibrated threshold: a bar per detector and attack."""
    data = [
        {"type": "bar", "name": str(det), "x": [str(a) for a in ds.attack.values],
         "y": ds.probability.sel(detector=det).values.tolist(),
         "marker": {"color": COLOURS[d % len(COLOURS)]}}
        for d, det in enumerate(ds.detector.values)
    ]  # fmt: skip
    layout = {"barmode": "group", "height": 320, "yaxis": {"range": [0, 1.02],
              "title": {"text": f"P(alarm within {ds.attrs.get('window', 10):g} s)"}},
              "margin": {"t": 20, "l": 60, "r": 10, "b": 60}}  # fmt: skip
    return {"data": data, "layout": layout}


def detect_report(folder: Path, out: Path, source: str) -> Path:
    ds = _open(folder)
    needed = {"probability", "auc", "roc_false_alarm", "roc_detection"}
    if not needed <= set(ds.data_vars):
        raise ResultError(f"{str(folder / 'detection.nc')!r}: not a `phalanx detect` result")
    figures = {"probability": figure_json(probability_figure(ds)),
               "roc": figure_json(roc_figure(ds))}  # fmt: skip
    cols = ["probability", "delay_median", "delay_mean", "false_alarms_before", "auc"]
    frame = ds[cols].to_dataframe().reset_index()
    rows = frame.to_dict("records")
    table = html_table(rows, ["detector", "attack", *cols], {
        "probability": "P(detect)", "delay_median": "median delay [s]",
        "delay_mean": "mean delay [s]", "false_alarms_before": "false alarms before [1/h]",
        "auc": "AUC"}, "detection", cols)  # fmt: skip
    cal = [{"detector": str(d), "threshold": float(ds.threshold.sel(detector=d)),
            "calibrated_rate": float(ds.calibrated_rate.sel(detector=d))}
           for d in ds.detector.values]  # fmt: skip
    cal_table = html_table(cal, ["detector", "threshold", "calibrated_rate"],
                           {"calibrated_rate": "false alarms per hour, calibration runs"},
                           "calibration", ["threshold", "calibrated_rate"])  # fmt: skip
    rate = ds.attrs.get("false_alarms_per_hour", float("nan"))
    sections = [
        section("probability", f"Detection at {rate:g} false alarms per hour", figures=[
            "probability"], paragraphs=[
            "Each detector's threshold is calibrated on the attack-free runs; a run detects "
            "an attack when a follower alarms within the window after its onset."],
            html=markup('<div class="scroll">' + table + "</div>")),
        section("roc", "ROC per attack kind", figures=["roc"], paragraphs=[
            "Over thresholds from 1/100 to 100 times the calibrated one: the probability of an "
            "alarm in the window after the onset, attacked against attack-free."]),
        section("calibration", "Calibrated thresholds", html=markup(cal_table)),
        section("provenance", "Provenance", html=markup(
            provenance_html(ds.attrs, [(k, v) for k, v in STUDY_PROVENANCE if k in ds.attrs]))),
    ]  # fmt: skip
    return render(out, kind="detect", figures=figures, sections=sections, failures=[],
                  title=f"{ds.attrs.get('scenario', '')}: attack detection",
                  subtitle=f"{ds.sizes['detector']} detectors x {ds.sizes['attack']} attack "
                  f"kinds; from {source}", created="",
                  data_json=markup(json_script({"kind": "detect"})))  # fmt: skip
