"""The hardened controller's evaluation table (docs/findings.md, section 4) from sweep stores.

    phalanx sweep hardened-mc --out runs/hardened-mc
    phalanx sweep hardening --out runs/hardening
    phalanx sweep hardened-prior --out runs/hardened-prior
    python examples/hardening_evaluation.py runs/hardened-mc runs/hardening runs/hardened-prior
    python examples/hardening_evaluation.py runs/hardened-mc:40 runs/hardening   # paired rows

One markdown row per grid cell of each store; STORE:N keeps the store's draws 0..N-1 only, so
that cells of stores with different sample counts are compared on the same draws.

Per run, the fleet RMS is the mean over the followers, the max the largest over them. A run is
"in the slow limit cycle" when a follower has more than 70 % of its torque power above 1 Hz at a
dominant frequency below 3 Hz: the "strong slow cycle" of docs/findings.md, section 3.1.
"Chatters" is the looser test of section 3.1 (more than 30 % above 1 Hz, at any frequency).
Only the public API is used (phalanx.open_sweep).
"""

from __future__ import annotations

import sys

import numpy as np
import scipy.stats

import phalanx as px

SLOW_CYCLE_HF, SLOW_CYCLE_F = 0.7, 3.0  # [1], [Hz]
CHATTER_HF = 0.3
PAPER_MAX = 0.06  # the paper's max-error bound under the sine attack (m, rad)


def mean_ci(x: np.ndarray) -> str:
    """Mean [95 % Student-t interval] (the mean alone for a single run)."""
    m = float(np.mean(x))
    if len(x) < 2:
        return f"{m:.4f}"
    half = float(scipy.stats.t.ppf(0.975, len(x) - 1) * np.std(x, ddof=1) / np.sqrt(len(x)))
    return f"{m:.4f} [{m - half:.4f}, {m + half:.4f}]"


def cell_label(runs, cell: int) -> str:
    """The cell's grid values as the sweep file wrote them (one grid axis here: controller)."""
    fixed = ("run", "sample", "cell")
    axes = [d for d in runs.coords if runs[d].dims == ("run",) and d not in fixed]
    picked = runs.isel(run=np.flatnonzero(runs.cell.values == cell)[0])
    values = [str(picked[a].values) for a in axes]
    return ", ".join(f"`{v}`" if v.startswith("{") else v for v in values)  # a table: as code


def rows(store: str):
    path, _, first = store.partition(":")
    runs = px.open_sweep(path)
    if first:
        runs = runs.isel(run=np.flatnonzero(runs["sample"].values < int(first)))
    for cell in np.unique(runs.cell.values):
        r = runs.isel(run=np.flatnonzero(runs.cell.values == cell))
        ok = r.status.values == "ok"
        r = r.isel(run=np.flatnonzero(ok))
        hf, f = r.hf_tau.values, r.f_tau.values
        slow = ((hf > SLOW_CYCLE_HF) & (np.nan_to_num(f, nan=np.inf) < SLOW_CYCLE_F)).any(1)
        chatter = (hf > CHATTER_HF).any(1)
        rms1, rms2 = r.rms_e1.mean("follower").values, r.rms_e2.mean("follower").values
        max1, max2 = r.max_e1.max("follower").values, r.max_e2.max("follower").values
        over = (np.maximum(max1, max2) > PAPER_MAX).mean()
        ratio = np.maximum(r.a_hat_v_ratio_end.max("follower"), r.a_hat_w_ratio_end.max("follower"))
        yield (
            f"| {cell_label(runs, int(cell))} | {ok.sum()} ({(~ok).sum()}) "
            f"| {slow.mean():.0%} | {chatter.mean():.0%} "
            f"| {mean_ci(rms1)} | {mean_ci(rms2)} "
            f"| {max1.max():.3f} / {max2.max():.3f} | {over:.0%} "
            f"| {float(ratio.mean()):.2f} ({float(ratio.max()):.2f}) "
            f"| {float(r.tv_tau.mean('follower').mean()):.1f} "
            f"| {float(r.peak_tau.max()):.0f} |"
        )


HEADER = (
    "| controller | runs (failed) | slow limit cycle | chatters | fleet RMS e1 [m], mean [95 % CI] "
    "| fleet RMS e2 [rad], mean [95 % CI] | worst max \\|e1\\| / \\|e2\\| | max \\|e\\| > 0.06 "
    "| max â / bound, last 20 s: mean (worst) | TV(τ) [N m/s], mean | peak \\|τ\\| [N m] |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|"
)

if __name__ == "__main__":
    print(HEADER)
    for path in sys.argv[1:]:
        for row in rows(path):
            print(row)
