"""Sweep stores with made-up results, written through the real plan, layout and store code but
without simulating: fast tests of the store layout, the summary, its figures and the CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

from phalanx.sweep import _store as store
from phalanx.sweep._runner import layout_of, store_attrs
from phalanx.sweep._spec import SweepPlan, load_sweep

GAINS = """
name = "gains"
base = "paper-sine"
set = ["sim.t_final=2.0"]
samples = SAMPLES
seed = 4
chunk_size = 2
metrics = ["rms_e1", "rms_e2", "settle_e1", "a_hat_v_max"]

[grid]
"controller.k1" = [2.0, 5.0, 10.0]
"controller.gamma_v" = [1.0, 25.0]

[random]
"robots[*].params.m_b" = { dist = "relative", p = 0.2 }
"attacks[0].signal.phase" = { dist = "uniform", low = 0.0, high = "2*pi" }

[traces]
vars = ["e1"]
rate = 1.0
"""
FOLLOWERS = (1, 2, 3, 4)


def gains_file(folder: Path, samples: int = 4, text: str = GAINS) -> Path:
    path = folder / "gains.toml"
    path.write_text(text.replace("SAMPLES", str(samples)))
    return path


def fake_chunk(plan: SweepPlan, chunk: int, t_len: int) -> xr.Dataset:
    """A chunk's results: rms_e1 = k1-dependent level plus a term in robot 1's drawn mass."""
    runs = np.array(plan.chunk_runs(chunk))
    first = [plan.cells[plan.cell_of(r)][0] for r in runs]
    k1 = np.array([v if isinstance(v, float) else 5.0 for v in first])
    m_b = np.array([(plan.draws(r) or [30.0])[0] for r in runs])
    rms_e1 = (1.0 / k1 + 1e-3 * m_b)[:, None] * np.linspace(1.0, 1.3, len(FOLLOWERS))
    n, n_f = len(runs), len(FOLLOWERS)
    data = {
        "status": ("run", np.array(["ok"] * n)),
        "error": ("run", np.array([""] * n)),
        "num_steps": ("run", np.full(n, 100, np.int64)),
        "trace_e1": (("run", "trace_time", "follower"), np.zeros((n, t_len, n_f))),
    }
    for m in plan.spec.metrics or ():
        data[m] = (("run", "follower"), np.full((n, n_f), 1.5))
    data["rms_e1"] = (("run", "follower"), rms_e1)
    data["rms_e2"] = (("run", "follower"), 0.5 * rms_e1)
    return xr.Dataset(data, coords={"run": runs, "follower": list(FOLLOWERS)})


def make_store(
    folder: Path, samples: int = 4, chunks: list[int] | None = None, text: str = GAINS
) -> tuple[Path, SweepPlan]:
    """A store of the GAINS sweep with the given chunks (default: all) written."""
    plan = load_sweep(gains_file(folder, samples, text))
    metrics = tuple(plan.spec.metrics or ())
    layout = layout_of(plan, FOLLOWERS, metrics)
    out = folder / "store"
    draws = np.array([plan.draws(r) for r in range(plan.n_runs)])
    store.create(
        out, layout, store_attrs(plan, FOLLOWERS, metrics), draws,
        [plan.overrides(r) for r in range(plan.n_runs)],
    )  # fmt: skip
    t_len = len(layout.trace_time) if layout.trace_time is not None else 0
    for c in range(plan.n_chunks) if chunks is None else chunks:
        store.write_chunk(out, fake_chunk(plan, c, t_len), {})
    return out, plan
