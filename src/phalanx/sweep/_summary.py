"""Summaries of a sweep store: means with 95 % confidence intervals per grid cell, failure
rates, histograms, and the random inputs that drive each metric (`drivers`). Pure functions of
the store; nothing is re-simulated.

Per run, a metric is reduced over the followers by the mean (the fleet average). Runs whose
status is not "ok" are counted in the failure rate and left out of the means. The interval is
Student's t: mean ± t(0.975, n − 1) · s / √n, with s the sample standard deviation over runs.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

_T975 = (  # t(0.975, dof) for dof = 1..30 (standard table)
    12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281,
    2.2010, 2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860,
    2.0796, 2.0739, 2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423,
)  # fmt: skip


def t_quantile_975(dof: int) -> float:
    """t(0.975, dof) of Student's distribution: a table up to dof 30 (4 decimals), a
    Cornish-Fisher expansion above (|error| < 1e-5)."""
    if dof < 1:
        return math.nan
    if dof <= len(_T975):
        return _T975[dof - 1]
    z = 1.959963984540054
    v = float(dof)
    g1 = (z**3 + z) / 4
    g2 = (5 * z**5 + 16 * z**3 + 3 * z) / 96
    g3 = (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / 384
    g4 = (79 * z**9 + 776 * z**7 + 1482 * z**5 - 1920 * z**3 - 945 * z) / 92160
    return z + g1 / v + g2 / v**2 + g3 / v**3 + g4 / v**4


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
                        "runs": n_total, "failed": n_failed,
                        "failure_rate": n_failed / n_total if n_total else math.nan,
                        "n": n, "mean": mean, "ci95_low": lo, "ci95_high": hi,
                    }
                )  # fmt: skip
    return pd.DataFrame(rows)


def histograms(ds: xr.Dataset, attrs: dict, out: Path, metrics=("rms_e1", "rms_e2")) -> list[Path]:
    """One PNG per metric: a histogram of the fleet-average value per grid cell (subplots)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = attrs.get("cell_labels") or ["all"]
    ok = ds.status.values == "ok"
    written = []
    out.mkdir(parents=True, exist_ok=True)
    for m in metrics:
        if m not in ds:
            continue
        n_cells = len(labels)
        cols = min(n_cells, 3)
        rows = math.ceil(n_cells / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
        values = fleet_mean(ds[m].values)
        for cell, label in enumerate(labels):
            ax = axes[cell // cols][cell % cols]
            v = values[(ds.cell.values == cell) & ok]
            v = v[np.isfinite(v)]
            # each cell on its own range: controllers' errors differ by orders of magnitude
            ax.hist(v, bins=np.histogram_bin_edges(v, bins=30) if v.size else 10,
                    color="tab:blue", alpha=0.8)  # fmt: skip
            if v.size:
                ax.axvline(v.mean(), color="k", lw=1, ls="--", label=f"mean {v.mean():.4g}")
                ax.legend(fontsize=7)
            ax.set_title(label, fontsize=8)
            ax.set_xlabel(f"{m} (fleet mean)")
            ax.set_ylabel("runs")
        for k in range(n_cells, rows * cols):
            axes[k // cols][k % cols].axis("off")
        fig.suptitle(f"{attrs.get('name', 'sweep')}: {m}")
        fig.tight_layout()
        path = out / f"hist_{m}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def _numeric_inputs(overrides: np.ndarray) -> pd.DataFrame:
    """One column per `--set` key whose value is a number, one row per run (NaN elsewhere)."""
    rows = []
    for text in overrides:
        row = {}
        for item in json.loads(str(text)):
            key, _, value = item.partition("=")
            try:
                row[key] = float(value)
            except ValueError:
                continue  # tables, strings, arrays: not a scalar input
        rows.append(row)
    return pd.DataFrame(rows)


def _ranks(x: np.ndarray) -> np.ndarray:
    return pd.Series(x).rank(method="average").to_numpy()


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation (Pearson's of the average ranks; NaN if either is constant)."""
    return _pearson(_ranks(x), _ranks(y))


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


def _p_value(measure: str, value: float, n: int) -> float:
    """Large-sample p-value of no association: sqrt(n - 1) rho ~ N(0, 1) for Spearman, and
    n R^2 ~ chi^2 with 2 degrees of freedom for the circular-linear R."""
    if measure == "spearman":
        return math.erfc(abs(value) * math.sqrt(max(n - 1, 0)) / math.sqrt(2.0))
    return math.exp(-n * value**2 / 2.0)


def is_angle(key: str) -> bool:
    """Inputs treated as angles (circular): keys ending in `phase` (attack signal phases)."""
    return key.rsplit(".", 1)[-1] == "phase"


DRIVER_COLUMNS = [
    "cell", "grid", "metric", "follower", "input", "measure", "value", "n", "p_value",
    "significant",
]  # fmt: skip


def drivers(ds: xr.Dataset, attrs: dict, alpha: float = 0.05) -> pd.DataFrame:
    """Which random inputs move which metric: per grid cell, the association between every
    numeric input that varies within the cell (the drawn `--set` values of each run) and every
    metric, per follower and for the fleet mean, over the cell's ok runs.

    The measure is Spearman's rank correlation rho (signed; it sees any monotone effect), or for
    an angle (`is_angle`) the circular-linear R of `circular_linear` (unsigned). Runs where the
    input or the metric is NaN (e.g. a settling time never reached) are left out of that pair.
    `significant` applies Bonferroni's correction within each cell: p < alpha / (number of pairs
    in the cell), so that by chance alone a cell shows a false driver with probability < alpha.
    """
    labels = attrs.get("cell_labels") or ["all"]
    inputs = _numeric_inputs(ds.overrides.values)
    ok = ds.status.values == "ok"
    rows = []
    for cell, label in enumerate(labels):
        sel = (ds.cell.values == cell) & ok
        x_cell = inputs[sel]
        x_ranks: dict[str, np.ndarray] = {}
        cell_rows = []
        for m in attrs["metrics"]:
            vals = ds[m].values[sel]  # (runs, followers)
            groups: list[tuple[int | str, np.ndarray]] = [
                (int(f), vals[:, j]) for j, f in enumerate(ds.follower.values)
            ]
            if vals.size:
                groups.append(("mean", fleet_mean(vals)))
            for who, y in groups:
                y_ok = np.isfinite(y)
                y_ranks = _ranks(y) if y_ok.all() else None
                for key in x_cell.columns:
                    x = x_cell[key].to_numpy()
                    use = np.isfinite(x) & y_ok
                    if use.sum() < 3:
                        continue
                    if is_angle(key):
                        measure, value = "circular", circular_linear(x[use], y[use])
                    elif use.all():  # the usual case: ranks of each input computed once
                        if key not in x_ranks:
                            x_ranks[key] = _ranks(x)
                        assert y_ranks is not None  # use.all() implies y_ok.all()
                        measure, value = "spearman", _pearson(x_ranks[key], y_ranks)
                    else:
                        measure, value = "spearman", spearman(x[use], y[use])
                    if math.isnan(value):
                        continue  # a constant input (a grid axis) or a constant metric
                    n = int(use.sum())
                    cell_rows.append(
                        {
                            "cell": cell, "grid": label, "metric": m, "follower": who,
                            "input": key, "measure": measure, "value": value, "n": n,
                            "p_value": _p_value(measure, value, n),
                        }
                    )  # fmt: skip
        for r in cell_rows:
            r["significant"] = r["p_value"] < alpha / len(cell_rows)
        rows += cell_rows
    return pd.DataFrame(rows, columns=DRIVER_COLUMNS)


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
    written: list[Path]  # histograms and drivers.csv, if a folder was given


def summarize_sweep(
    store_path: str | os.PathLike,
    *,
    per_follower: bool = False,
    out: str | os.PathLike | None = None,
) -> SweepSummary:
    """Means with 95 % Student-t confidence intervals of every stored metric per grid cell (of
    the fleet mean per run, or per follower), the failed runs, and the random inputs that drive
    each metric (Spearman rho; circular-linear R for phases; per-cell Bonferroni threshold).
    With `out`, writes the histograms and drivers.csv there."""
    from . import _store

    path = Path(store_path)
    attrs = _store.read_attrs(path)
    runs = _store.open_runs(path)
    failed = runs.status.values != "ok"
    failures = pd.DataFrame(
        {"run": runs.run.values[failed].astype(int), "error": runs.error.values[failed]}
    )
    influence = drivers(runs, attrs)
    written: list[Path] = []
    if out is not None:
        folder = Path(out)
        written = histograms(runs, attrs, folder)
        folder.mkdir(parents=True, exist_ok=True)
        influence.to_csv(folder / "drivers.csv", index=False)  # always: never a stale file
        written.append(folder / "drivers.csv")
    return SweepSummary(
        name=str(attrs.get("name")),
        n_runs=int(attrs.get("n_runs", runs.sizes["run"])),
        n_done=runs.sizes["run"],
        per_follower=per_follower,
        table=summarize(runs, attrs, per_follower=per_follower),
        failures=failures,
        drivers=influence,
        strongest=strongest_drivers(influence),
        written=written,
    )


def open_sweep(store_path: str | os.PathLike) -> xr.Dataset:
    """Every completed run of a sweep store as one Dataset (dim `run`, sorted; `follower`,
    `trace_time` where kept), with the store's attributes (the sweep file, its seed, the
    resolved base scenario, versions)."""
    from . import _store

    path = Path(store_path)
    attrs = _store.read_attrs(path)
    runs = _store.open_runs(path)
    runs.attrs.update(attrs)
    return runs
