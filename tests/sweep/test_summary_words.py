"""A sweep's metrics use the window `phalanx run` uses, a window past the runs' end is refused,
and the summary never prints a bare nan: it says which window and why a value is missing."""

from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest
import xarray as xr
from rich.console import Console

from phalanx.cli import _common, _sweep
from phalanx.sweep._spec import SweepFileError, load_sweep
from phalanx.sweep._summary import metrics_window, missing_values, summarize_sweep

from ._synthetic import make_store

SHORT = 'name = "short"\nbase = "paper-sine"\nset = ["sim.t_final=4", "sim.sample_rate=10"]\n'


def test_a_window_past_the_runs_end_is_refused_with_what_to_do(tmp_path):
    path = tmp_path / "late.toml"
    path.write_text(SHORT + "metrics_t_start = 10\n")
    with pytest.raises(SweepFileError) as info:
        load_sweep(path)
    assert info.value.render() == (
        f"{path}: metrics_t_start: 10 s is at or past the end of run 0 (all), at 4 s "
        "(sim.t_final): its errors' RMS and max would have no sample; leave metrics_t_start "
        "out for each run's own window (t >= 10 s in a run of at least 20 s, otherwise its "
        "second half)"
    )


def test_without_a_start_each_run_takes_its_own_window(tmp_path):
    path = tmp_path / "short.toml"
    path.write_text(SHORT)
    assert load_sweep(path).spec.metrics_t_start is None
    assert metrics_window({"metrics_t_start": None}).startswith("each run's own window")
    assert metrics_window({"metrics_t_start": 10.0}) == "t >= 10 s"


def _printed(monkeypatch, summary) -> tuple[str, str]:
    out = Console(record=True, width=250, file=io.StringIO())
    err = Console(record=True, width=250, file=io.StringIO())
    monkeypatch.setattr(_sweep, "console", out)
    monkeypatch.setattr(_common, "err_console", err)  # say_warning's console
    _sweep._print_summary(summary)
    return out.export_text(), err.export_text()


def test_one_run_per_cell_says_so_instead_of_a_nan_interval(tmp_path, monkeypatch):
    store_path, _ = make_store(tmp_path, samples=1)
    text, _ = _printed(monkeypatch, summarize_sweep(store_path))
    assert "- (one run)" in text and "nan" not in text.lower()
    assert "windowed metrics over each run's own window" in " ".join(text.split())


def test_a_metric_without_value_is_said_not_printed_as_nan(tmp_path, monkeypatch):
    store_path, _ = make_store(tmp_path, samples=2)
    s = summarize_sweep(store_path)
    table = s.table.copy()
    table.loc[0, ["n", "mean", "ci95_low", "ci95_high"]] = [0, np.nan, np.nan, np.nan]
    s = dataclasses.replace(s, table=table, missing=["rms_e1: 2 of 2 ..."])
    text, err = _printed(monkeypatch, s)
    assert "no value" in text and "nan" not in text.lower()
    assert "warning: rms_e1: 2 of 2 ..." in err


def test_missing_values_counts_the_completed_runs_without_a_value():
    ds = xr.Dataset(
        {
            "status": ("run", ["ok", "ok", "failed"]),
            "rms_e1": (("run", "follower"), [[0.1, np.nan], [0.1, 0.2], [np.nan, np.nan]]),
            "rms_e2": (("run", "follower"), [[0.1, 0.1], [0.1, 0.2], [np.nan, np.nan]]),
        }
    )
    lines = missing_values(ds, {"metrics": ["rms_e1", "rms_e2"], "metrics_t_start": 1.0})
    assert lines == [
        "rms_e1: 1 of 2 completed runs have no value for some follower (window t >= 1 s; "
        "`phalanx metrics` of a run kept with full_series says why)"
    ]
