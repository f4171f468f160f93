"""examples/hardening_evaluation.py, which computes the tables of docs/findings.md section 4 from
sweep stores: its definitions (the slow limit cycle, chattering, the paper's bound, the
estimate ratio) on a store with made-up results whose answers are known."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import numpy as np
import xarray as xr

from phalanx.sweep import _store as store
from phalanx.sweep._runner import layout_of, store_attrs
from phalanx.sweep._spec import load_sweep

SCRIPT = Path(__file__).parents[2] / "examples" / "hardening_evaluation.py"
SWEEP = """
name = "fake-hardening"
base = "paper-sine"
set = ["sim.t_final=2.0"]
samples = 4
seed = 1
chunk_size = 4
metrics = ["rms_e1", "max_e1", "rms_e2", "max_e2", "peak_tau", "tv_tau", "hf_tau", "f_tau",
           "a_hat_v_max", "a_hat_v_ratio_end", "a_hat_w_ratio_end"]

[grid]
controller = [{ kind = "secure" }, { kind = "secure-hardened" }]
"""
FOLLOWERS = (1, 2, 3, 4)


def evaluation():
    spec = importlib.util.spec_from_file_location("hardening_evaluation", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def fake_store(folder: Path) -> Path:
    """Cell 0 ("secure"), draws 0-3, on follower 4: a slow cycle (80 % above 1 Hz at 2.5 Hz),
    a fast chatter (80 % at 6 Hz), a mild one (40 % at 2 Hz), and one without a spectral peak
    (NaN frequency). Cell 1: no chatter at all."""
    (folder / "s.toml").write_text(SWEEP)
    plan = load_sweep(folder / "s.toml")
    metrics = tuple(plan.spec.metrics or ())
    layout = layout_of(plan, FOLLOWERS, metrics)
    out = folder / "store"
    draws = np.array([plan.draws(r) for r in range(plan.n_runs)])
    overrides = [plan.overrides(r) for r in range(plan.n_runs)]
    store.create(out, layout, store_attrs(plan, FOLLOWERS, metrics), draws, overrides)
    n_f = len(FOLLOWERS)
    for chunk in range(plan.n_chunks):
        runs = np.array(plan.chunk_runs(chunk))
        cells = np.array([plan.cell_of(r) for r in runs])
        n = len(runs)
        value = {m: np.full((n, n_f), 0.01) for m in metrics}
        value["hf_tau"] = np.full((n, n_f), 0.01)
        value["f_tau"] = np.full((n, n_f), 4.0)
        value["a_hat_v_ratio_end"] = np.where(cells[:, None] == 0, 7.0, 1.2) * np.ones((1, n_f))
        value["a_hat_w_ratio_end"] = np.full((n, n_f), 1.0)
        value["max_e1"] = np.full((n, n_f), 0.02)
        value["rms_e1"] = np.where(cells[:, None] == 0, 0.008, 0.005) * np.ones((1, n_f))
        for k, run in enumerate(runs):
            if cells[k] == 0:
                hf, f = [(0.8, 2.5), (0.8, 6.0), (0.4, 2.0), (0.9, np.nan)][run % 4]
                value["hf_tau"][k, 3], value["f_tau"][k, 3] = hf, f
                if run % 4 == 0:
                    value["max_e1"][k, 2] = 0.07  # breaks the paper's 0.06 bound
        data = {
            "status": ("run", np.array(["ok"] * n)),
            "error": ("run", np.array([""] * n)),
            "num_steps": ("run", np.full(n, 100, np.int64)),
            **{m: (("run", "follower"), v) for m, v in value.items()},
        }
        chunk_ds = xr.Dataset(data, coords={"run": runs, "follower": list(FOLLOWERS)})
        store.write_chunk(out, chunk_ds, {})
    return out


def cells(row: str) -> list[str]:
    """A markdown row's cells (an escaped \\| is part of a cell)."""
    return [c.strip() for c in re.split(r"(?<!\\)\|", row.strip()[1:-1])]


def test_the_definitions_of_the_findings_table(tmp_path):
    rows = [cells(r) for r in evaluation().rows(str(fake_store(tmp_path)))]
    header = cells(evaluation().HEADER.splitlines()[0])
    by_name = [dict(zip(header, r, strict=True)) for r in rows]
    paper, hardened = by_name
    assert (paper["controller"], hardened["controller"]) == ("secure", "secure-hardened")
    assert paper["runs (failed)"] == "4 (0)"
    assert paper["slow limit cycle"] == "25%"  # only the 2.5 Hz one: fast, mild, no-peak are not
    assert paper["chatters"] == "100%"  # > 30 % above 1 Hz, at any frequency or none: all 4
    assert paper["max \\|e\\| > 0.06"] == "25%"
    assert paper["fleet RMS e1 [m], mean [95 % CI]"] == "0.0080 [0.0080, 0.0080]"
    assert paper["max â / bound, last 20 s: mean (worst)"] == "7.00 (7.00)"  # max of v, w
    assert (hardened["slow limit cycle"], hardened["chatters"]) == ("0%", "0%")
    assert hardened["max â / bound, last 20 s: mean (worst)"] == "1.20 (1.20)"


def test_a_store_can_be_cut_to_its_first_draws(tmp_path):
    out = fake_store(tmp_path)
    rows = [cells(r) for r in evaluation().rows(f"{out}:1")]
    assert [r[1] for r in rows] == ["1 (0)", "1 (0)"]
    assert rows[0][2] == "100%"  # draw 0 is the slow cycle
    assert rows[0][4] == "0.0080"  # one draw: a mean without an interval
