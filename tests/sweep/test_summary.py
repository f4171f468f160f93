"""The summary's statistics (scipy's t and Spearman p-values, the circular-linear R and its
p-value), the per-cell notes, and its figures (units, ticks, metric against a grid axis)."""

from __future__ import annotations

import itertools
import math
import re

import matplotlib
import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.figure import Figure
from PIL import Image
from scipy import stats

from phalanx.io._figures import FigureOptions
from phalanx.sweep._summary import (
    circular_linear,
    circular_p_value,
    driver_notes,
    drivers,
    spearman,
    strongest_drivers,
    summarize_sweep,
)

from ._synthetic import make_store


def runs_dataset(metric, draws, inputs, cells=None, status=None):
    """A flat sweep Dataset as open_runs gives it: dim run, numeric draws per input."""
    n = metric.shape[0]
    return xr.Dataset(
        {
            "rms_e1": (("run", "follower"), metric),
            "status": ("run", np.array(status or ["ok"] * n)),
            "draw": (("run", "input"), np.asarray(draws, float)),
        },
        coords={
            "run": np.arange(n),
            "follower": np.arange(1, metric.shape[1] + 1),
            "input": list(inputs),
            "cell": ("run", np.zeros(n, np.int64) if cells is None else np.asarray(cells)),
        },
    )


def threshold_and_phase(n: int = 40):
    """Follower 1's metric is a threshold in the mass m, follower 2's a cosine of the phase,
    follower 3's noise; the last run failed."""
    rng = np.random.default_rng(3)
    mass, phase = rng.uniform(24, 36, n), rng.uniform(0, 2 * np.pi, n)
    metric = np.stack(
        [
            np.where(mass > 30, 0.02, 0.005) + 1e-4 * rng.standard_normal(n),
            np.cos(phase) + 0.05 * rng.standard_normal(n),  # no trend in the raw angle
            rng.standard_normal(n),
        ],
        -1,
    )
    ds = runs_dataset(metric, np.stack([mass, phase], -1), ["m", "a.phase"],
                      status=["ok"] * (n - 1) + ["failed"])  # fmt: skip
    return ds, {"metrics": ["rms_e1"], "cell_labels": ["all"]}, mass, phase


def test_drivers_find_threshold_and_circular_effects_and_not_noise():
    ds, attrs, mass, phase = threshold_and_phase()
    table = drivers(ds, attrs)
    assert (table.n == 39).all() and len(table) == 2 * 4  # failed run out; 3 followers + mean
    ok = ds.status.values == "ok"
    by = table.set_index(["follower", "input"])
    m1 = by.loc[(1, "m")]
    want = stats.spearmanr(mass[ok], ds.rms_e1.values[ok, 0])
    assert m1.measure == "spearman" and m1.significant
    assert m1.value == pytest.approx(want.statistic) and m1.p_value == want.pvalue
    assert m1.value > 0.7  # a step is monotone, not linear: rho < 1 from the noise within
    p2 = by.loc[(2, "a.phase")]
    assert p2.measure == "circular" and p2.value > 0.9 and p2.significant
    # a rank correlation with the raw angle sees much less of the same effect
    assert abs(spearman(phase[ok], ds.rms_e1.values[ok, 1])[0]) < p2.value - 0.2
    assert not by.loc[3].significant.any()  # noise is no driver
    assert by.p_value.between(0, 1).all()
    top = strongest_drivers(table)
    assert {(1, "m"), (2, "a.phase")} <= set(zip(top.follower, top.input, strict=True))
    assert not {3} & set(top.follower)


def test_spearman_p_value_is_scipys_and_sharper_than_the_normal_approximation():
    rng = np.random.default_rng(8)
    x = rng.uniform(size=20)
    y = x + 0.15 * rng.standard_normal(20)
    rho, p = spearman(x, y)
    want = stats.spearmanr(x, y)
    assert (rho, p) == (want.statistic, want.pvalue)
    normal = math.erfc(abs(rho) * math.sqrt(19) / math.sqrt(2))  # the former approximation
    assert rho > 0.7 and p < normal / 10  # at n = 20 it was ten times too conservative


@pytest.mark.parametrize("n", [3, 4, 6])
def test_spearman_p_value_is_exact_for_a_handful_of_runs(n):
    """scipy's t approximation says p = 0 for rho = 1 at n = 3; the exact p is 1/3."""
    rng = np.random.default_rng(n)
    for x, y in ((np.arange(n, dtype=float), np.arange(n) ** 2.0),
                 (rng.standard_normal(n), rng.standard_normal(n))):  # fmt: skip
        rho = abs(stats.spearmanr(x, y).statistic)
        every = [abs(stats.spearmanr(x, y[list(p)]).statistic)
                 for p in itertools.permutations(range(n))]  # fmt: skip
        exact = np.mean(np.array(every) >= rho - 1e-12)
        assert spearman(x, y)[1] == pytest.approx(exact, abs=1e-12)
    assert spearman(np.arange(3.0), np.arange(3.0))[1] == pytest.approx(1 / 3)
    ties = np.array([1.0, 1.0, 2.0, 3.0])  # ties: scipy's p, the exact table assumes none
    assert spearman(ties, np.arange(4.0))[1] == stats.spearmanr(ties, np.arange(4.0)).pvalue


def null_r2(n: int, draws: int, rng) -> np.ndarray:
    """R² of rank(y) on (cos, sin) of uniform angles, y independent (least squares)."""
    theta, y = rng.uniform(0, 2 * np.pi, (draws, n)), rng.standard_normal((draws, n))
    ry = y.argsort(1).argsort(1).astype(float)
    ry -= ry.mean(1, keepdims=True)
    design = np.stack([np.cos(theta), np.sin(theta)], -1)
    design -= design.mean(1, keepdims=True)
    beta = np.linalg.solve(
        design.transpose(0, 2, 1) @ design, (design.transpose(0, 2, 1) @ ry[..., None])
    )
    fit = (design @ beta)[..., 0]
    return (fit**2).sum(1) / (ry**2).sum(1)


def test_circular_p_value_is_the_f_test_and_holds_its_level_at_small_n():
    for r, n in ((0.3, 40), (0.6, 12), (0.95, 5)):
        f = (n - 3) * r**2 / (2 * (1 - r**2))
        assert circular_p_value(r, n) == pytest.approx(stats.f.sf(f, 2, n - 3), rel=1e-9)
    assert math.isnan(circular_p_value(0.5, 3))
    # under the null, p < 0.01 in about 1 % of sweeps of 20 runs; the former n R² ~ chi²(2)
    # rule gave 0.7 % there and 0.013 % (8x too few) at p < 0.001
    rng = np.random.default_rng(12)
    r2 = null_r2(20, 40_000, rng)
    p = circular_p_value(np.sqrt(r2), 20)
    assert 0.008 < np.mean(p < 0.01) < 0.016
    assert 0.0007 < np.mean(p < 0.001) < 0.0025
    assert np.mean(np.exp(-20 * r2 / 2) < 0.001) < 0.0004  # what the chi² rule did


def test_circular_linear_is_the_multiple_correlation_of_the_ranks():
    rng = np.random.default_rng(5)
    x, y = rng.uniform(0, 2 * np.pi, 60), rng.standard_normal(60)
    y = y + np.sin(x + 1.0)
    ry = stats.rankdata(y)
    design = np.column_stack([np.ones_like(x), np.cos(x), np.sin(x)])
    fit = design @ np.linalg.lstsq(design, ry, rcond=None)[0]
    r2 = 1 - np.sum((ry - fit) ** 2) / np.sum((ry - ry.mean()) ** 2)
    assert circular_linear(x, y) == pytest.approx(math.sqrt(r2), rel=1e-9)
    assert circular_linear(x, np.exp(3 * y)) == pytest.approx(circular_linear(x, y), rel=1e-12)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(0, 2 * np.pi), min_size=5, max_size=30, unique=True),
    st.floats(0, 2 * np.pi),
    st.integers(0, 2**32 - 1),
)
def test_circular_linear_does_not_depend_on_the_angle_origin(angles, shift, seed):
    x = np.array(angles)
    y = np.random.default_rng(seed).standard_normal(x.size)
    r = circular_linear(x, y)
    assert math.isnan(r) or 0.0 <= r <= 1.0
    shifted = circular_linear(np.mod(x + shift, 2 * np.pi), y)
    assert (math.isnan(r) and math.isnan(shifted)) or shifted == pytest.approx(r, abs=1e-9)


def test_bonferroni_threshold_is_per_cell():
    """The same moderate effect is significant in a cell with 2 pairs and not in one with 402."""
    rng = np.random.default_rng(5)
    n = 40
    mass = np.linspace(24.0, 36.0, n)
    effect = 0.6 * stats.rankdata(mass) / n + rng.uniform(0, 1, n)
    noise = rng.standard_normal((n, 200))
    draws = np.vstack([np.column_stack([mass, np.full((n, 200), 1.0)]),  # constant: no pairs
                       np.column_stack([mass, noise])])  # fmt: skip
    ds = runs_dataset(np.concatenate([effect, effect])[:, None], draws,
                      ["m", *(f"z{j}" for j in range(200))], cells=[0] * n + [1] * n)  # fmt: skip
    table = drivers(ds, {"metrics": ["rms_e1"], "cell_labels": ["small", "large"]})
    row = table[(table.input == "m") & (table.follower == 1)].set_index("cell")
    p = row.loc[0, "p_value"]
    assert row.loc[1, "p_value"] == p  # the same data in both cells
    assert 0.05 / 402 < p < 0.05 / 2  # between the two cells' thresholds
    assert row.loc[0, "significant"] and not row.loc[1, "significant"]


def test_notes_say_which_cells_have_too_few_runs():
    metric = np.arange(7.0)[:, None]
    draws = np.arange(7.0)[:, None]
    ds = runs_dataset(metric, draws, ["m"], cells=[0, 0, 0, 0, 1, 1, 2],
                      status=["ok"] * 5 + ["failed", "ok"])  # fmt: skip
    attrs = {"metrics": ["rms_e1"], "cell_labels": ["k1=2", "k1=5", "k1=10"]}
    assert set(drivers(ds, attrs).cell) == {0}
    assert driver_notes(ds, attrs) == [
        "k1=5: 1 ok run(s); drivers need at least 3 per cell",
        "k1=10: 1 ok run(s); drivers need at least 3 per cell",
    ]
    no_draws = ds.drop_vars(["draw", "input"])
    assert driver_notes(no_draws, attrs)[0] == (
        "the sweep draws no random input ([random] is empty): nothing to relate"
    )
    assert driver_notes(no_draws, attrs)[1:] == driver_notes(ds, attrs)
    constant = ds.assign(draw=ds.draw * 0)  # drawn, but the same in every run
    assert driver_notes(constant, attrs)[0] == "k1=2: no random input varies within the cell"


def _plain(label) -> str:
    """A tick label's text without matplotlib's mathtext wrapper."""
    text = label.get_text().replace("−", "-")
    return re.sub(r"^\$\\mathdefault\{(.*)\}\$$", r"\1", text)


def test_histograms_have_units_and_few_readable_ticks(tmp_path):
    from phalanx.sweep._summary import _histogram

    fig = Figure()
    ax = fig.subplots()
    values = 2.3e-3 + 1e-5 * np.random.default_rng(0).standard_normal(50)
    _histogram(ax, values, "rms_e1")
    fig.draw_without_rendering()
    assert ax.get_xlabel() == "RMS |e1| [m], fleet mean"
    labels = [_plain(t) for t in ax.get_xticklabels() if t.get_text()]
    assert 2 <= len(labels) <= 6 and all(len(t) <= 8 for t in labels), labels
    assert ax.xaxis.get_offset_text().get_text()  # the common part as an offset, once
    assert all(float(_plain(t)).is_integer() for t in ax.get_yticklabels())  # run counts
    assert "mean 0.0023 m" in [t.get_text() for t in ax.get_legend().get_texts()]


@pytest.mark.slow  # ~10 s: real processes or many figures
def test_summary_figures_follow_the_options_and_plot_metrics_against_grid_axes(tmp_path):
    out, _ = make_store(tmp_path, samples=4)
    with matplotlib.rc_context({"svg.fonttype": "none"}):  # text as text, to search it
        s = summarize_sweep(out, out=tmp_path / "fig", figures=FigureOptions(format="svg"))
    names = sorted(p.name for p in s.written)
    assert names == ["drivers.csv", "hist_rms_e1.svg", "hist_rms_e2.svg", "vs_gamma_v.svg",
                     "vs_k1.svg"]  # fmt: skip
    svg = (tmp_path / "fig" / "vs_k1.svg").read_text()
    assert "controller.k1" in svg and "RMS |e1| [m], fleet mean" in svg
    assert "gamma_v=1.0" in svg and "gamma_v=25.0" in svg  # one line per other-axis value
    png = summarize_sweep(out, out=tmp_path / "png", figures=FigureOptions(dpi=50))
    assert {p.suffix for p in png.written} == {".png", ".csv"}
    with Image.open(tmp_path / "png" / "vs_k1.png") as im:  # paper style: two columns, 7 in
        assert im.size[0] == pytest.approx(7 * 50, abs=2)


def test_metric_against_a_grid_axis_shows_each_cells_mean_and_interval(tmp_path):
    from phalanx.sweep import _store as store
    from phalanx.sweep._summary import _against, _cell_values, summarize

    out, _ = make_store(tmp_path, samples=4)
    runs, attrs = store.open_runs(out), store.read_attrs(out)
    table = summarize(runs, attrs)
    fig = Figure()
    ax = fig.subplots()
    _against(ax, table.set_index(["cell", "metric"]), _cell_values(runs, attrs), "k1", "rms_e1")
    lines = {c.get_label(): c for c in ax.containers}
    assert set(lines) == {"gamma_v=1.0", "gamma_v=25.0"}
    got = lines["gamma_v=25.0"].lines[0].get_ydata()
    want = table[(table.metric == "rms_e1") & table.grid.str.endswith("gamma_v=25.0")]
    np.testing.assert_array_equal(got, want["mean"].to_numpy())  # k1 = 2, 5, 10 in order
    bars = lines["gamma_v=25.0"].lines[2][0].get_segments()  # one vertical bar per cell
    np.testing.assert_allclose([b[:, 1] for b in bars], want[["ci95_low", "ci95_high"]])
    assert ax.get_xscale() == "linear"  # k1 spans 2-10: a ratio of 5
    runs_one = runs.isel(run=runs.sample.values == 0)  # one run per cell: points, no bars
    one = summarize(runs_one, attrs).set_index(["cell", "metric"])
    ax2 = Figure().subplots()
    _against(ax2, one, _cell_values(runs_one, attrs), "gamma_v", "rms_e1")
    assert ax2.get_xscale() == "log"  # gamma_v spans 1-25
    for c in ax2.containers:
        assert all(np.ptp(b[:, 1]) == 0 for b in c.lines[2][0].get_segments())
