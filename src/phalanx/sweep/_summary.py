"""Summaries of a sweep store: means with 95 % confidence intervals per grid cell, failure
rates, histograms, metric-versus-parameter plots, and the random inputs that drive each metric
(`drivers`). Pure functions of the store; nothing is re-simulated.

Per run, a metric is reduced over the followers by the mean (the fleet average). Runs whose
status is not "ok" are counted in the failure rate and left out of the means. The interval is
Student's t: mean ± t(0.975, n − 1) · s / √n, with s the sample standard deviation over runs.
"""

from __future__ import annotations

import functools
import itertools
import math
import os
import textwrap
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import xarray as xr
from scipy import stats

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..io._figures import FigureOptions

MIN_DRIVER_RUNS = 3  # ok runs a cell needs before any association is computed
HISTOGRAM_METRICS = ("rms_e1", "rms_e2")


def t_quantile_975(dof: int) -> float:
    """t(0.975, dof) of Student's distribution (NaN for dof < 1)."""
    return float(stats.t.ppf(0.975, dof)) if dof >= 1 else math.nan


def mean_ci(values: np.ndarray) -> tuple[int, float, float, float]:
    """(n, mean, lower, upper) of the finite values; 95 % t interval."""
    x = np.asarray(values, float)
    x = x[np.isfinite(x)]
    n = x.size
    if n == 0:
        return 0, math.nan, math.nan, math.nan
    m = float(x.mean())
    if n == 1:
        return 1, m, math.nan, math.nan
    half = t_quantile_975(n - 1) * float(x.std(ddof=1)) / math.sqrt(n)
    return n, m, m - half, m + half


def fleet_mean(values: np.ndarray) -> np.ndarray:
    """Mean over the last axis (followers) of the finite values; NaN where none is finite."""
    finite = np.isfinite(values)
    n = finite.sum(axis=-1)
    total = np.where(finite, values, 0.0).sum(axis=-1)
    return np.where(n > 0, total / np.maximum(n, 1), np.nan)


def summarize(ds: xr.Dataset, attrs: dict, per_follower: bool = False) -> pd.DataFrame:
    """One row per (grid cell[, follower], metric): n, failures, mean, CI."""
    labels = attrs.get("cell_labels") or ["all"]
    rows = []
    ok = ds.status.values == "ok"
    for cell, label in enumerate(labels):
        in_cell = ds.cell.values == cell
        n_total = int(in_cell.sum())
        n_failed = int((in_cell & ~ok).sum())
        sel = in_cell & ok
        for m in attrs["metrics"]:
            vals = ds[m].values[sel]  # (runs, followers)
            groups = (
                [(int(f), vals[:, j]) for j, f in enumerate(ds.follower.values)]
                if per_follower
                else [("mean", fleet_mean(vals))]
            )
            for who, v in groups:
                n, mean, lo, hi = mean_ci(v)
                rows.append(
                    {
                        "cell": cell, "grid": label, "follower": who, "metric": m,
                        "unit": metric_unit(m), "runs": n_total, "failed": n_failed,
                        "failure_rate": n_failed / n_total if n_total else math.nan,
                        "n": n, "mean": mean, "ci95_low": lo, "ci95_high": hi,
                    }
                )  # fmt: skip
    return pd.DataFrame(rows)


def metric_unit(name: str) -> str:
    """The unit of a stored metric in UDUNITS syntax ("1": dimensionless)."""
    from ..analysis._metrics import UNITS

    return UNITS.get(name, "1")


def metric_label(name: str) -> str:
    """`RMS |e1| [m]`-style axis label of a metric."""
    from ..analysis._metrics import COMPARISON_COLUMNS

    label = COMPARISON_COLUMNS.get(name, (name, ""))[0]
    unit = metric_unit(name)
    return f"{label} [{unit}]" if unit != "1" else label


# ----------------------------------------------------------------- figures
PAPER_RC = {
    "font.family": "serif", "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8,
    "xtick.labelsize": 7, "ytick.labelsize": 7, "legend.fontsize": 7,
}  # fmt: skip
PAPER_WIDTH = 3.5  # [in]: one column of a two-column paper; 7 in spans both


def _style(options: FigureOptions):
    """matplotlib's settings for the style (paper: small serif type)."""
    import matplotlib

    rc: Any = PAPER_RC if options.style == "paper" else {}
    return matplotlib.rc_context(rc)


def _options(options: FigureOptions | None) -> FigureOptions:
    from ..io._figures import FigureOptions

    return options if options is not None else FigureOptions()


def _panels(options: FigureOptions, n: int) -> tuple[Figure, list[Axes]]:
    """A figure of `n` panels, at most 3 per row: one or two paper columns wide, or screen
    sized."""
    from matplotlib.figure import Figure

    cols = min(n, 3)
    rows = math.ceil(n / cols)
    if options.style == "paper":
        size = (PAPER_WIDTH if cols == 1 else 2 * PAPER_WIDTH, 2.0 * rows + 0.4)
    else:
        size = (4.2 * cols, 3.2 * rows)
    fig = Figure(figsize=size, layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[n:]:
        ax.set_axis_off()
    return fig, list(axes[:n])


def _readable_ticks(ax: Axes, integer_y: bool = False) -> None:
    """Few ticks, and small or large values as a ×10^k offset instead of long labels."""
    from matplotlib.ticker import MaxNLocator, ScalarFormatter

    ax.xaxis.set_major_locator(MaxNLocator(nbins=4))
    ax.yaxis.set_major_locator(MaxNLocator(nbins=4, integer=integer_y))
    for axis in (ax.xaxis, ax.yaxis):
        if isinstance(axis.get_major_formatter(), ScalarFormatter):
            fmt = ScalarFormatter(useMathText=True)
            fmt.set_powerlimits((-2, 3))
            axis.set_major_formatter(fmt)


def _save(fig: Figure, out: Path, stem: str, options: FigureOptions) -> Path:
    path = out / f"{stem}.{options.format}"
    fig.savefig(path, dpi=options.dpi)
    fig.clear()
    return path


def histograms(
    ds: xr.Dataset,
    attrs: dict,
    out: Path,
    metrics=HISTOGRAM_METRICS,
    options: FigureOptions | None = None,
) -> list[Path]:
    """One figure per metric: a histogram of the fleet-average value per grid cell (panels),
    with the metric's unit on the axis."""
    options = _options(options)
    labels = attrs.get("cell_labels") or ["all"]
    ok = ds.status.values == "ok"
    written = []
    out.mkdir(parents=True, exist_ok=True)
    for m in metrics:
        if m not in ds:
            continue
        with _style(options):
            fig, axes = _panels(options, len(labels))
            values = fleet_mean(ds[m].values)
            for cell, (ax, label) in enumerate(zip(axes, labels, strict=True)):
                v = values[(ds.cell.values == cell) & ok]
                _histogram(ax, v[np.isfinite(v)], m)
                ax.set_title(textwrap.fill(label, 34))  # long labels wrap, never overlap
            if options.show_titles:
                fig.suptitle(f"{attrs.get('name', 'sweep')}: {metric_label(m)} per grid cell")
            written.append(_save(fig, out, f"hist_{m}", options))
    return written


def _histogram(ax: Axes, v: np.ndarray, metric: str) -> None:
    ax.set_xlabel(metric_label(metric) + ", fleet mean")
    ax.set_ylabel("runs")
    if not v.size:
        ax.text(0.5, 0.5, "no ok run", ha="center", va="center", transform=ax.transAxes)
        ax.set_xticks([])
        ax.set_yticks([])
        return
    # each cell on its own range: controllers' errors differ by orders of magnitude
    bins: Any = np.histogram_bin_edges(v, bins="auto")
    ax.hist(v, bins=bins, color="tab:blue", alpha=0.8)
    unit = metric_unit(metric)
    ax.axvline(v.mean(), color="k", lw=1, ls="--",
               label=f"mean {v.mean():.3g}" + (f" {unit}" if unit != "1" else ""))  # fmt: skip
    ax.legend()
    _readable_ticks(ax, integer_y=True)


def parameter_plots(
    table: pd.DataFrame,
    ds: xr.Dataset,
    attrs: dict,
    out: Path,
    options: FigureOptions | None = None,
) -> list[Path]:
    """Per numeric grid axis: every metric's cell mean with its 95 % interval against the
    axis, one line per combination of the other axes (`vs_<axis>.<format>`)."""
    options = _options(options)
    rows = table[table.follower == "mean"].set_index(["cell", "metric"])
    values = _cell_values(ds, attrs)
    written = []
    for dim, key in zip(attrs.get("grid_dims", []), attrs.get("grid_keys", []), strict=True):
        xs = {cell: v[dim] for cell, v in values.items()}
        if not _numeric(xs.values()) or len(set(xs.values())) < 2:
            continue
        with _style(options):
            fig, axes = _panels(options, len(attrs["metrics"]))
            for ax, m in zip(axes, attrs["metrics"], strict=True):
                _against(ax, rows, values, dim, m)
                ax.set_xlabel(key)
                ax.set_ylabel(metric_label(m) + ", fleet mean")
            if options.show_titles:
                fig.suptitle(
                    f"{attrs.get('name', 'sweep')}: mean and 95 % CI over ok runs per cell"
                )
            written.append(_save(fig, out, f"vs_{dim}", options))
    return written


def _cell_values(ds: xr.Dataset, attrs: dict) -> dict[int, dict[str, Any]]:
    """Each cell's grid values (from its completed runs)."""
    dims = attrs.get("grid_dims", [])
    out: dict[int, dict[str, Any]] = {}
    for k, cell in enumerate(ds.cell.values):
        out.setdefault(int(cell), {d: ds[d].values[k].item() for d in dims})
    return out


def _numeric(values) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def _against(ax: Axes, rows: pd.DataFrame, values: dict, dim: str, metric: str) -> None:
    """One errorbar line per combination of the other grid axes, dodged so none hides another."""
    groups: dict[str, list[int]] = {}
    for cell, v in sorted(values.items()):
        rest = ", ".join(f"{d}={x}" for d, x in v.items() if d != dim)
        groups.setdefault(rest, []).append(cell)
    all_x = np.array([float(v[dim]) for v in values.values()])
    log = bool(all_x.min() > 0 and all_x.max() / all_x.min() >= 10)
    markers = "osD^vP*X"
    for j, (rest, cells) in enumerate(groups.items()):
        cells = sorted(cells, key=lambda c: float(values[c][dim]))
        x = np.array([float(values[c][dim]) for c in cells])
        stats_ = np.array(
            [[rows.loc[(c, metric), k] for k in ("mean", "ci95_low", "ci95_high")] for c in cells]
        )
        shift = (j - (len(groups) - 1) / 2) * 0.02
        x = x * 10**shift if log else x + shift * float(np.ptp(all_x))
        err = np.abs(stats_[:, 1:].T - stats_[:, 0])
        ax.errorbar(x, stats_[:, 0], yerr=np.where(np.isfinite(err), err, 0.0), capsize=3,
                    marker=markers[j % len(markers)], ms=4, lw=1, label=rest or None)  # fmt: skip
    if log:
        ax.set_xscale("log")
    else:
        _readable_ticks(ax)
    if len(groups) > 1:
        ax.legend()


# ----------------------------------------------------------------- drivers
def _ranks(x: np.ndarray) -> np.ndarray:
    return pd.Series(x).rank(method="average").to_numpy()


EXACT_SPEARMAN_MAX_N = 9  # up to 9! = 362880 orderings, enumerated once per n


def spearman(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Spearman's rank correlation and its two-sided p-value; NaN if either is constant.

    The p-value is scipy's (Student's t on n − 2 degrees of freedom), except for n <= 9
    without ties, where that approximation is far off (at n = 3 it gives p = 0 for rho = 1,
    whose exact p is 1/3): there it is the exact permutation p-value."""
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return math.nan, math.nan
    res = stats.spearmanr(x, y)
    rho, p = float(res.statistic), float(res.pvalue)
    n = x.size
    if n <= EXACT_SPEARMAN_MAX_N and len(set(x)) == n and len(set(y)) == n:
        p = float(np.mean(_spearman_null(n) >= abs(rho) - 1e-12))
    return rho, p


@functools.cache
def _spearman_null(n: int) -> np.ndarray:
    """|rho| of every ordering of n distinct ranks against 0..n-1 (the exact null)."""
    perms = np.array(list(itertools.permutations(range(n))), dtype=np.int64)
    d2 = ((perms - np.arange(n)) ** 2).sum(axis=1)
    return np.abs(1.0 - 6.0 * d2 / (n * (n * n - 1)))


def _pearson(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a - a.mean(), b - b.mean()
    den = math.sqrt(float(a @ a) * float(b @ b))
    return float(a @ b) / den if den > 0 else math.nan


def circular_linear(angle: np.ndarray, y: np.ndarray) -> float:
    """Mardia's circular-linear correlation R in [0, 1] between an angle and the ranks of y:
    the multiple correlation of rank(y) on (cos, sin) of the angle, so that it does not depend
    on where the angle's zero lies (a rank correlation with the raw angle would). NaN if y is
    constant or the angle takes fewer than three distinct values."""
    ry, c, s = _ranks(y), np.cos(angle), np.sin(angle)
    r_yc, r_ys, r_cs = _pearson(ry, c), _pearson(ry, s), _pearson(c, s)
    den = 1.0 - r_cs**2
    if not (np.isfinite([r_yc, r_ys, r_cs]).all() and den > 1e-12):
        return math.nan
    r2 = (r_yc**2 + r_ys**2 - 2.0 * r_yc * r_ys * r_cs) / den
    return math.sqrt(min(max(r2, 0.0), 1.0))


def circular_p_value(r, n: int):
    """p-value of no association for the circular-linear R of n runs: R² is a regression's
    coefficient of determination on two regressors, so F = (n − 3) R² / (2 (1 − R²)) follows
    F(2, n − 3) under independence, whose survival function is (1 − R²)^((n − 3)/2).

    Unlike the large-sample n R² ~ χ²(2) (Mardia and Jupp 2000, §11.2.2), this matches the
    exact null mean of R² (2 / (n − 1)) and can reach small p at small n (χ² cannot go below
    e^(−n/2)); simulated under the null with rank(y), it rejects at 1.2-1.6x its nominal
    level at p = 0.001 for n = 20-40 and within 1.1x for n >= 100 (tests/sweep/test_summary)."""
    r2 = np.clip(np.asarray(r, float) ** 2, 0.0, 1.0)
    return np.where(n > 3, (1.0 - r2) ** ((n - 3) / 2.0), np.nan)


def is_angle(key: str) -> bool:
    """Inputs treated as angles (circular): keys ending in `phase` (attack signal phases)."""
    return key.rsplit(".", 1)[-1] == "phase"


DRIVER_COLUMNS = [
    "cell", "grid", "metric", "follower", "input", "measure", "value", "n", "p_value",
    "significant",
]  # fmt: skip


def _inputs(ds: xr.Dataset) -> pd.DataFrame:
    """The random draws, one column per input and one row per run (none without draws)."""
    if "draw" not in ds:
        return pd.DataFrame(index=range(ds.sizes["run"]))
    return pd.DataFrame(ds.draw.values, columns=[str(k) for k in ds.input.values])


def _association(key: str, x: np.ndarray, y: np.ndarray) -> tuple[str, float, float] | None:
    """(measure, value, p) of one input against one metric, or None where it is undefined."""
    if is_angle(key):
        if x.size <= 3:
            return None
        value = circular_linear(x, y)
        return "circular", value, float(circular_p_value(value, x.size))
    rho, p = spearman(x, y)
    return "spearman", rho, p


def drivers(ds: xr.Dataset, attrs: dict, alpha: float = 0.05) -> pd.DataFrame:
    """Which random inputs move which metric: per grid cell, the association between every
    random input that varies within the cell (the run's draws, `draw`) and every metric, per
    follower and for the fleet mean, over the cell's ok runs.

    The measure is Spearman's rank correlation rho (signed; it sees any monotone effect), or for
    an angle (`is_angle`) the circular-linear R of `circular_linear` (unsigned). Runs where the
    input or the metric is NaN (e.g. a settling time never reached) are left out of that pair.
    `significant` applies Bonferroni's correction within each cell: p < alpha / (number of pairs
    in the cell), so that by chance alone a cell shows a false driver with probability < alpha.
    """
    labels = attrs.get("cell_labels") or ["all"]
    inputs = _inputs(ds)
    ok = ds.status.values == "ok"
    rows = []
    for cell, label in enumerate(labels):
        sel = (ds.cell.values == cell) & ok
        if sel.sum() < MIN_DRIVER_RUNS:
            continue
        x_cell = inputs[sel]
        cell_rows = []
        for m in attrs["metrics"]:
            vals = ds[m].values[sel]  # (runs, followers)
            groups: list[tuple[int | str, np.ndarray]] = [
                (int(f), vals[:, j]) for j, f in enumerate(ds.follower.values)
            ]
            groups.append(("mean", fleet_mean(vals)))
            for who, y in groups:
                for key in x_cell.columns:
                    x = x_cell[key].to_numpy()
                    use = np.isfinite(x) & np.isfinite(y)
                    if use.sum() < MIN_DRIVER_RUNS:
                        continue
                    found = _association(key, x[use], y[use])
                    if found is None or math.isnan(found[1]):
                        continue  # a constant input or a constant metric
                    cell_rows.append(
                        {
                            "cell": cell, "grid": label, "metric": m, "follower": who,
                            "input": key, "measure": found[0], "value": found[1],
                            "n": int(use.sum()), "p_value": found[2],
                        }
                    )  # fmt: skip
        for r in cell_rows:
            r["significant"] = r["p_value"] < alpha / len(cell_rows)
        rows += cell_rows
    return pd.DataFrame(rows, columns=DRIVER_COLUMNS)


def driver_notes(ds: xr.Dataset, attrs: dict) -> list[str]:
    """Why a cell has no driver rows: too few ok runs, or no random input that varies."""
    labels = attrs.get("cell_labels") or ["all"]
    inputs = _inputs(ds)
    notes = []
    if not len(inputs.columns):
        notes.append("the sweep draws no random input ([random] is empty): nothing to relate")
    ok = ds.status.values == "ok"
    for cell, label in enumerate(labels):
        sel = (ds.cell.values == cell) & ok
        n = int(sel.sum())
        if n < MIN_DRIVER_RUNS:
            notes.append(
                f"{label}: {n} ok run(s); drivers need at least {MIN_DRIVER_RUNS} per cell"
            )
        elif len(inputs.columns) and not (inputs[sel].nunique() > 1).any():
            notes.append(f"{label}: no random input varies within the cell")
    return notes


def strongest_drivers(table: pd.DataFrame, per_cell: int = 5) -> pd.DataFrame:
    """The `per_cell` significant rows of `drivers` with the smallest p-values in each cell."""
    if table.empty:
        return table
    strong = table[table.significant].sort_values(["cell", "p_value"], kind="stable")
    return strong.groupby("cell", sort=True).head(per_cell)


@dataclass(frozen=True)
class SweepSummary:
    """What `phalanx summary` reports of a sweep store."""

    name: str
    n_runs: int  # runs the sweep has
    n_done: int  # runs completed in the store
    per_follower: bool
    table: pd.DataFrame  # per grid cell and metric: n, failures, mean and 95 % CI
    failures: pd.DataFrame  # run, error of every failed or invalid run
    drivers: pd.DataFrame  # every (cell, metric, follower, random input) association
    strongest: pd.DataFrame  # those beyond the cell's Bonferroni threshold
    written: list[Path]  # figures and drivers.csv, if a folder was given
    notes: list[str] = field(default_factory=list)  # cells without drivers, and why
    window: str = ""  # the windowed metrics' window, in words (metrics_window)
    missing: list[str] = field(default_factory=list)  # metrics some ok runs have no value of


def metrics_window(attrs: dict) -> str:
    """The window of a store's windowed metrics (RMS, max, IAE, ITAE, chattering), in words."""
    t_start = attrs.get("metrics_t_start")
    if t_start is None:
        return "each run's own window (t >= 10 s in a run of at least 20 s, else its second half)"
    return f"t >= {float(t_start):g} s"


def missing_values(ds: xr.Dataset, attrs: dict) -> list[str]:
    """One line per metric that some completed (ok) runs have no value of, for any follower:
    how many, and where to see why (a NaN is never shown without a word)."""
    ok = ds.status.values == "ok"
    n_ok = int(ok.sum())
    out = []
    for m in attrs["metrics"]:
        lacking = int(np.isnan(ds[m].values[ok]).any(axis=1).sum()) if n_ok else 0
        if lacking:
            out.append(
                f"{m}: {lacking} of {n_ok} completed runs have no value for some follower "
                f"(window {metrics_window(attrs)}; `phalanx metrics` of a run kept with "
                "full_series says why)"
            )
    return out


def summarize_sweep(
    store_path: str | os.PathLike,
    *,
    per_follower: bool = False,
    out: str | os.PathLike | None = None,
    figures: FigureOptions | None = None,
) -> SweepSummary:
    """Means with 95 % Student-t confidence intervals of every stored metric per grid cell (of
    the fleet mean per run, or per follower), the failed runs, and the random inputs that drive
    each metric (Spearman rho; circular-linear R for phases; per-cell Bonferroni threshold).
    With `out`, writes there the histograms, a metric-versus-parameter plot per numeric grid
    axis (`figures`: format, dpi, style) and drivers.csv."""
    from . import _store

    path = Path(store_path)
    attrs = _store.read_attrs(path)
    runs = _store.open_runs(path)
    failed = runs.status.values != "ok"
    failures = pd.DataFrame(
        {"run": runs.run.values[failed].astype(int), "error": runs.error.values[failed]}
    )
    influence = drivers(runs, attrs)
    table = summarize(runs, attrs, per_follower=per_follower)
    written: list[Path] = []
    if out is not None:
        folder = Path(out)
        written = histograms(runs, attrs, folder, options=figures)
        means = table if not per_follower else summarize(runs, attrs)
        written += parameter_plots(means, runs, attrs, folder, options=figures)
        influence.to_csv(folder / "drivers.csv", index=False)  # always: never a stale file
        written.append(folder / "drivers.csv")
    return SweepSummary(
        name=str(attrs.get("name")),
        n_runs=int(attrs.get("n_runs", runs.sizes["run"])),
        n_done=runs.sizes["run"],
        per_follower=per_follower,
        table=table,
        failures=failures,
        drivers=influence,
        strongest=strongest_drivers(influence),
        written=written,
        notes=driver_notes(runs, attrs),
        window=metrics_window(attrs),
        missing=missing_values(runs, attrs),
    )


def open_sweep(store_path: str | os.PathLike) -> xr.Dataset:
    """Every completed run of a sweep store as one Dataset (dim `run`, sorted; `follower`,
    `trace_time`, `input` where kept; each grid axis, `sample` and `cell` as coordinates along
    `run`), with the store's attributes (the sweep file, its seed, the resolved base scenario,
    versions). `xarray.open_zarr(store_path)` gives the same data over the grid axes."""
    from . import _store

    path = Path(store_path)
    attrs = _store.read_attrs(path)
    runs = _store.open_runs(path)
    runs.attrs.update(attrs)
    return runs
