"""The report of a `phalanx detect` folder: its table carries the study's exact numbers, and
its figures the ROC of every detector and attack."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import xarray as xr

import phalanx as px
from phalanx.detection._evaluate import ROC_POINTS, auc


def _study(folder):
    rng = np.random.default_rng(0)
    dets, attacks = ["chi2", "cusum"], ["bias", "sine-1"]
    fa = rng.uniform(0, 1, (2, 2, ROC_POINTS))  # in the order of thresholds, not of the curve
    fa[..., :4] = 0.0  # ties in x: drawn in increasing y
    pd_ = np.sqrt(fa) * np.linspace(0.5, 1.0, ROC_POINTS)
    aucs = np.array([[auc(fa[i, j], pd_[i, j]) for j in range(2)] for i in range(2)])
    ds = xr.Dataset(
        {
            "probability": (("detector", "attack"), rng.uniform(0, 1, (2, 2))),
            "delay_median": (("detector", "attack"), rng.uniform(0, 5, (2, 2))),
            "delay_mean": (("detector", "attack"), rng.uniform(0, 5, (2, 2))),
            "false_alarms_before": (("detector", "attack"), rng.uniform(0, 2, (2, 2))),
            "auc": (("detector", "attack"), aucs),
            "roc_false_alarm": (("detector", "attack", "point"), fa),
            "roc_detection": (("detector", "attack", "point"), pd_),
            "threshold": (("detector",), [17.0, 25.0]),
            "calibrated_rate": (("detector",), [0.9, 1.0]),
        },
        coords={"detector": dets, "attack": attacks},
        attrs={"scenario": "paper-sine", "false_alarms_per_hour": 1.0, "window": 10.0,
               "runs": 100, "attack_runs": 20, "command": "phalanx detect paper-sine"},
    )  # fmt: skip
    folder.mkdir()
    ds.to_netcdf(folder / "detection.nc", engine="h5netcdf")
    return ds


def test_the_report_of_a_detect_folder_shows_its_numbers(tmp_path):
    ds = _study(tmp_path / "detect")
    page = px.report(tmp_path / "detect").read_text()
    assert (tmp_path / "detect" / "report.html").is_file()
    for det in ds.detector.values:
        for att in ds.attack.values:
            want = float(ds.auc.sel(detector=det, attack=att))
            cells = re.findall(r'data-col="auc" data-value="([^"]+)"', page)
            assert any(float(c) == want for c in cells), (det, att)
    assert "phalanx detect paper-sine" in page  # the command that made it
    figures = json.loads(re.search(r"const PHALANX_FIGURES = (\{.*?\});\n", page).group(1))
    roc = figures["roc"]
    curves = [t for t in roc["data"] if t.get("name") in ("chi2", "cusum")]
    assert len(curves) == 4 and all(len(t["x"]) == ROC_POINTS for t in curves)
    for t in curves:  # along the curve: x increasing, ties in increasing y
        x, y = np.asarray(t["x"]), np.asarray(t["y"])
        assert np.all(np.diff(x) >= 0) and np.all(np.diff(y[x == 0.0]) >= 0)


def test_a_folder_with_a_broken_detection_file_is_one_error(tmp_path):
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "detection.nc").write_text("not netcdf")
    with pytest.raises(px.ResultError, match=r"detection\.nc.*unreadable"):
        px.report(tmp_path / "d")
