"""Sweeps end to end: replay bit for bit, invariance to workers and chunk size, failures kept,
summaries, resume refusal, CLI. Tiny runs (1 s of paper-sine) sharing one compiled structure per
guard setting; the compiled programs come from JAX's persistent cache after the first test run."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
import typer
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from typer.testing import CliRunner

from phalanx.cli._sweep import register
from phalanx.sweep import _store as store
from phalanx.sweep._replay import replay
from phalanx.sweep._runner import SweepRefused, run_sweep
from phalanx.sweep._spec import SweepError, load_sweep
from phalanx.sweep._summary import mean_ci, summarize, t_quantile_975

SWEEP = """
name = "tiny"
base = "paper-sine"
set = ["sim.t_final=1.0"]
samples = 3
seed = 11
chunk_size = CHUNK
metrics_t_start = 0.5
full_series = [0]
full_series_failed = true

[grid]   # the second cell fails: robot 1 starts faster than sim.max_speed (one structure)
"robots[1].velocity" = [[0.0, 0.0], [60.0, 0.0]]

[random]
"robots[*].params.m_b" = { dist = "relative", p = 0.2 }
"attacks[*].signal.phase" = { dist = "uniform", low = 0.0, high = "2*pi" }

[traces]
vars = ["e1", "e2"]
rate = 2.0
"""
N_RUNS = 6


def write_sweep(folder, chunk: int, name: str = "tiny.toml", extra: str = "") -> str:
    path = folder / name
    path.write_text(extra + SWEEP.replace("CHUNK", str(chunk)))  # extra: top-level keys
    return str(path)


@pytest.fixture(scope="module")
def inline_store(tmp_path_factory):
    """The reference: computed in this process (no dask), chunks of 2."""
    folder = tmp_path_factory.mktemp("inline")
    plan = load_sweep(write_sweep(folder, 2))
    report = run_sweep(plan, folder / "store", workers=0)
    assert report.computed == N_RUNS and not report.task_errors
    return folder / "store"


def metric_bits(ds, names=("rms_e1", "max_e1", "rms_e2", "max_e2", "peak_tau")):
    return {m: store.bits(ds[m].values) for m in names}


@pytest.mark.slow
def test_store_content_and_failures_recorded(inline_store):
    ds = store.open_runs(inline_store)
    attrs = store.read_attrs(inline_store)
    assert list(ds.run.values) == list(range(N_RUNS))
    assert list(ds.status.values) == ["ok"] * 3 + ["failed"] * 3
    for run in (3, 4, 5):  # failed runs keep their message; the sweep went on
        msg = str(ds.error.sel(run=run).values)
        assert "exceeded the maximum speed" in msg and "at t = " in msg
    assert all(e == "" for e in ds.error.values[:3])
    # per-run overrides are stored: a run IS a scenario
    ovr = json.loads(str(ds.overrides.sel(run=4).values))
    assert ovr[0] == "robots[1].velocity=[60.0, 0.0]" and any("params.m_b" in o for o in ovr)
    assert ds.rms_e1.dims == ("run", "follower") and ds.sizes["follower"] == 4
    assert ds.trace_e1.sizes["trace_time"] == 3  # 0, 0.5, 1.0 s at 2 Hz
    assert np.isfinite(ds.trace_e1.values[:3]).all()
    for key in ("sweep_file", "fingerprint", "base_scenario", "git_commit", "phalanx_version"):
        assert attrs[key]
    assert attrs["seed"] == 11 and set(store.DEPENDENCIES) <= set(attrs["dependencies"])
    assert (inline_store / "full" / "run-000000.nc").is_file()  # full_series
    assert (inline_store / "full" / "run-000004.nc").is_file()  # full_series_failed


@pytest.mark.slow
def test_replay_random_runs_bit_for_bit(inline_store):
    ds = store.open_runs(inline_store)
    rng = np.random.default_rng()
    for run in [*sorted(rng.choice(N_RUNS, size=2, replace=False)), 0]:
        rep = replay(inline_store, int(run))
        assert rep.identical, (run, rep.mismatches)
        full = rep.dataset
        assert full.attrs["status"] == str(ds.status.sel(run=run).values)
        # the stored decimated traces are samples of the full series, bit for bit
        followers = list(ds.follower.values)
        tt = ds.trace_time.values
        keep = tt <= float(full.time[-1]) + 1e-12
        got = full.e1.sel(robot=followers).sel(time=tt[keep], method="nearest").values
        np.testing.assert_array_equal(
            store.bits(got), store.bits(ds.trace_e1.sel(run=run).values[keep])
        )


@pytest.mark.slow
def test_same_results_with_dask_workers_and_chunk_sizes(inline_store, tmp_path):
    ref = store.open_runs(inline_store)
    for workers, chunk in ((1, 3), (2, 1)):  # (worker processes, chunk size)
        plan = load_sweep(write_sweep(tmp_path, chunk, name=f"s{workers}.toml"))
        out = tmp_path / f"store{workers}"
        report = run_sweep(plan, out, workers=workers)
        assert not report.task_errors
        ds = store.open_runs(out)
        assert list(ds.run.values) == list(range(N_RUNS))
        assert len(store.completed_chunks(out)) == math.ceil(N_RUNS / chunk)
        for m, b in metric_bits(ds).items():
            np.testing.assert_array_equal(b, metric_bits(ref)[m], err_msg=f"{m} {workers}")
        np.testing.assert_array_equal(store.bits(ds.trace_e2), store.bits(ref.trace_e2))
        assert list(ds.status.values) == list(ref.status.values)
        assert list(ds.error.values) == list(ref.error.values)
        assert list(ds.overrides.values) == list(ref.overrides.values)


@pytest.mark.slow
def test_resume_refused_when_sweep_file_changed(inline_store, tmp_path):
    plan = load_sweep(write_sweep(tmp_path, 2, extra='description = "changed"\n'))
    with pytest.raises(SweepRefused, match="differs from the one the store was started with"):
        run_sweep(plan, inline_store, resume=True, workers=0)
    with pytest.raises(SweepRefused, match="--resume"):
        run_sweep(plan, inline_store, workers=0)


@pytest.mark.slow
def test_resume_of_complete_store_computes_nothing(inline_store):
    plan = load_sweep(inline_store.parent / "tiny.toml")
    report = run_sweep(plan, inline_store, resume=True, workers=0)
    assert report.computed == 0 and report.done_before == N_RUNS


@pytest.mark.slow
def test_summary_means_and_confidence_intervals(inline_store):
    ds = store.open_runs(inline_store)
    attrs = store.read_attrs(inline_store)
    df = summarize(ds, attrs)
    row = df[(df.cell == 0) & (df.metric == "rms_e1")].iloc[0]
    per_run = ds.rms_e1.values[:3].mean(axis=1)
    half = t_quantile_975(2) * per_run.std(ddof=1) / np.sqrt(3)
    assert row.n == 3 and row.failed == 0
    assert row["mean"] == pytest.approx(per_run.mean(), rel=1e-14)
    assert row.ci95_low == pytest.approx(per_run.mean() - half, rel=1e-12)
    assert row.ci95_high == pytest.approx(per_run.mean() + half, rel=1e-12)
    failed = df[df.cell == 1].iloc[0]
    assert failed.failure_rate == 1.0 and failed.n == 0 and math.isnan(failed["mean"])
    per_f = summarize(ds, attrs, per_follower=True)
    assert set(per_f.follower) == {1, 2, 3, 4}


def test_t_quantile():
    scipy_stats = pytest.importorskip("scipy.stats")
    for dof in (1, 2, 3, 4, 5, 10, 30, 100, 1000):
        assert t_quantile_975(dof) == pytest.approx(scipy_stats.t.ppf(0.975, dof), abs=2e-3)
    n, m, lo, hi = mean_ci(np.array([1.0, 2.0, np.nan, 3.0]))
    assert n == 3 and m == 2.0 and lo < 2.0 < hi


# ------------------------------------------------------------------ CLI
def _app() -> typer.Typer:
    app = typer.Typer()
    register(app)
    return app


@pytest.fixture(scope="module")
def cli():
    app, runner = _app(), CliRunner()
    return lambda *args: runner.invoke(app, list(args), env={"COLUMNS": "160"})


def assert_one_line_error(result, *fragments):
    assert result.exit_code == 2, (result.exit_code, result.output)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    assert "Traceback" not in result.output


@pytest.mark.slow
def test_cli_summary_and_replay(cli, inline_store, tmp_path):
    res = cli("summary", str(inline_store), "--figures", str(tmp_path / "fig"))
    assert res.exit_code == 0, res.output
    assert "95 % CI" in res.stdout and "rms_e1" in res.stdout
    assert (tmp_path / "fig" / "hist_rms_e1.png").is_file()
    assert (tmp_path / "fig" / "hist_rms_e2.png").is_file()
    drivers = pd.read_csv(tmp_path / "fig" / "drivers.csv")  # 3 ok runs: nothing beyond chance
    assert {"input", "measure", "value", "p_value", "significant"} <= set(drivers.columns)
    assert (drivers.n == 3).all() and not drivers.significant.any()
    assert "no random input passes the Bonferroni threshold" in res.stdout
    narrow = CliRunner().invoke(  # a narrow terminal wraps the labels, never cuts them
        _app(), ["summary", str(inline_store), "--figures", str(tmp_path / "fig")],
        env={"COLUMNS": "60"},
    )  # fmt: skip
    assert narrow.exit_code == 0 and "…" not in narrow.stdout, narrow.stdout
    res = cli("replay", str(inline_store), "2", "--out", str(tmp_path / "r2"))
    assert res.exit_code == 0, res.output
    assert "bit for bit" in res.stdout
    assert (tmp_path / "r2" / "result.nc").is_file() and (
        tmp_path / "r2" / "scenario.toml"
    ).is_file()
    assert_one_line_error(cli("replay", str(inline_store), "99"), "run 99 is not in")


@pytest.mark.slow
def test_cli_bad_input(cli, inline_store, tmp_path):
    assert_one_line_error(cli("sweep", str(tmp_path / "missing.toml")), "no such sweep file")
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "paper-sine"\nsamples = 0\n[random]\n"x.y" = { dist = "beta" }\n')
    assert_one_line_error(cli("sweep", str(bad), "--out", str(tmp_path / "o")), "bad.toml")
    assert_one_line_error(cli("summary", str(tmp_path)), "not a phalanx sweep store")
    changed = write_sweep(tmp_path, 2, extra="paired = true\n")
    assert_one_line_error(
        cli("sweep", changed, "--out", str(inline_store), "--resume"), "cannot resume"
    )
    for command in ("sweep", "summary", "replay"):
        res = cli(command, "--help")
        assert res.exit_code == 0 and "--" in res.stdout


def test_sweep_file_errors_have_key_paths(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'base = "paper-sine"\nsamples = 0\nfoo = 1\n'
        '[random]\n"robots[*].params.m_b" = { dist = "normal", mean = 1.0, std = -1.0 }\n'
    )
    with pytest.raises(SweepError) as exc:
        load_sweep(bad)
    text = str(exc.value)
    assert f"{bad}: samples:" in text and "unknown key 'foo'" in text
    assert "random.robots[*].params.m_b.std" in text
    bad.write_text('base = "paper-sine"\n[grid]\n"controller.k1" = [-1.0]\n')
    with pytest.raises(SweepError, match=r"controller\.k1"):
        load_sweep(bad)


def test_a_random_key_that_is_also_a_grid_axis_is_refused(tmp_path):
    bad = tmp_path / "overlap.toml"
    bad.write_text(
        'base = "paper-sine"\n[grid]\n"robots[4].params.d1" = [4.0, 6.0]\n'
        '[random]\n"robots[*].params.d1" = { dist = "relative", p = 0.2 }\n'
    )
    with pytest.raises(
        SweepError,
        match=r"random\.robots\[\*\]\.params\.d1: robots\[4\]\.params\.d1 overlaps the grid axis",
    ):
        load_sweep(bad)
    table = '"robots[4].params" = [{ d1 = 4.0, m_b = 30.0 }, { d1 = 6.0, m_b = 30.0 }]'
    bad.write_text(  # a table the grid spells out, with d1 in it
        f'base = "paper-sine"\n[grid]\n{table}\n'
        '[random]\n"robots[*].params.d1" = { dist = "relative", p = 0.2 }\n'
    )
    with pytest.raises(SweepError, match=r"overlaps the grid axis robots\[4\]\.params"):
        load_sweep(bad)
    fine = tmp_path / "fine.toml"  # the grid's tables leave k1 out: a draw of it replaces nothing
    fine.write_text(
        'base = "paper-sine"\n[grid]\ncontroller = [{ kind = "secure" }]\n'
        '[random]\n"controller.k1" = { dist = "uniform", low = 4.0, high = 6.0 }\n'
    )
    assert load_sweep(fine).n_runs == 1


def test_draws_depend_on_seed_and_run_only(tmp_path):
    plan_a = load_sweep(write_sweep(tmp_path, 2, name="a.toml"))
    plan_b = load_sweep(write_sweep(tmp_path, 5, name="b.toml"))
    assert [plan_a.overrides(r) for r in range(N_RUNS)] == [
        plan_b.overrides(r) for r in range(N_RUNS)
    ]
    ovr = plan_a.overrides(1)
    assert len(ovr) == 1 + 4 + 6  # grid + m_b of 4 followers (not the root) + 6 attack phases
    assert not any(o.startswith("robots[0].") for o in ovr)
    paired = load_sweep(write_sweep(tmp_path, 2, name="p.toml", extra="paired = true\n"))
    assert paired.overrides(0)[1:] == paired.overrides(3)[1:]  # same draws in every cell


def test_bundled_monte_carlo_compares_controllers_on_paired_draws():
    """sweeps/paper-mc.toml: 1000 runs, one grid cell per controller kind, the same draws in
    every cell, labels that name the kind, and each cell's first run is a valid scenario."""
    from pathlib import Path

    from phalanx.scenario._load import load_scenario

    plan = load_sweep(Path(__file__).parents[2] / "sweeps" / "paper-mc.toml")
    assert plan.n_runs == 1000
    kinds = ["secure", "dsc-rbfn", "kinematic", "sliding-mode"]
    assert [plan.cell_label(c) for c in range(4)] == [f"controller={k}" for k in kinds]
    draws = [plan.overrides(c * 250 + 17)[1:] for c in range(4)]
    assert draws[0] == draws[1] == draws[2] == draws[3]
    assert plan.overrides(17)[1:] != plan.overrides(18)[1:]
    for c, kind in enumerate(kinds):
        scn = load_scenario(plan.spec.base, plan.overrides(c * 250))
        assert scn.controller.kind == kind


def test_bundled_chattering_sweep_reuses_the_monte_carlo_draws():
    """sweeps/chattering.toml: run k of its eps = 0.5 cell is run k of paper-mc (same draws, so
    docs/findings.md can compare the two stores run by run), and its metrics are valid."""
    from pathlib import Path

    from phalanx.analysis._metrics import RUN_METRICS
    from phalanx.scenario._load import load_scenario

    sweeps = Path(__file__).parents[2] / "sweeps"
    plan, mc = load_sweep(sweeps / "chattering.toml"), load_sweep(sweeps / "paper-mc.toml")
    assert plan.n_runs == 200
    assert [plan.cell_label(c) for c in range(2)] == ["controller.eps=0.5", "controller.eps=2.0"]
    for k in (0, 17, 99):
        assert plan.overrides(k)[1:] == mc.overrides(k)[1:] == plan.overrides(100 + k)[1:]
    assert set(plan.spec.metrics) <= set(RUN_METRICS)
    assert load_scenario(plan.spec.base, plan.overrides(100)).controller.eps == 2.0
    damping = load_sweep(sweeps / "damping-f4.toml")  # the intervention of the same section
    assert damping.n_runs == 150 and set(damping.spec.metrics) <= set(RUN_METRICS)
    for cell, d1 in enumerate((4.0, 5.0, 6.0)):  # only robot 4's d1 differs between cells
        scn = load_scenario(damping.spec.base, damping.overrides(cell * 50 + 7))
        assert [r.params.d1 for r in scn.robots if r.id == 4] == [d1]
        assert damping.overrides(cell * 50 + 7)[1:] == damping.overrides(7)[1:]


@pytest.mark.slow
def test_sweep_keeps_comparison_metrics(tmp_path):
    """Chattering and attack-estimate metrics can be kept per run, and replay checks them."""
    from phalanx.analysis._metrics import comparison_table
    from phalanx.io._results import load

    sweep = tmp_path / "m.toml"
    sweep.write_text(
        'base = "paper-sine"\nset = ["sim.t_final=2.0"]\nsamples = 2\nmetrics_t_start = 0.5\n'
        'metrics = ["rms_e1", "hf_tau", "f_tau", "tv_tau", "a_hat_v_max"]\nfull_series = [1]\n'
        '[random]\n"robots[*].params.m_b" = { dist = "relative", p = 0.2 }\n'
    )
    run_sweep(load_sweep(sweep), tmp_path / "store", workers=0)
    ds = store.open_runs(tmp_path / "store")
    assert store.read_attrs(tmp_path / "store")["metrics"] == [
        "rms_e1", "hf_tau", "f_tau", "tv_tau", "a_hat_v_max"
    ]  # fmt: skip
    full = comparison_table(load(tmp_path / "store" / "full" / "run-000001.nc"), t_start=0.5)
    for m in ("hf_tau", "f_tau", "tv_tau", "a_hat_v_max"):
        want = full[m].sel(robot=list(ds.follower.values)).values
        np.testing.assert_array_equal(ds[m].sel(run=1).values, want)
        assert np.isfinite(want).all() and (want > 0).all()
    assert (ds.hf_tau.values < 1).all()  # a 1.5 s window resolves frequencies below 1 Hz
    assert (ds.f_tau.values > 1).all()  # the dominant frequency above the cutoff
    assert replay(tmp_path / "store", 0).identical
    sweep.write_text(sweep.read_text().replace('"a_hat_v_max"', '"a_hat_max"'))
    with pytest.raises(SweepRefused, match=r"unknown metric.*a_hat_max.*available: rms_e1"):
        run_sweep(load_sweep(sweep), tmp_path / "store2", workers=0)


def _synthetic_store(n: int = 40):
    """Follower 1's metric is a threshold in the mass m, follower 2's a cosine of the phase,
    follower 3's noise; k is constant and the controller table is not a number."""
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
    overrides = [
        json.dumps(['controller={ kind = "secure" }', f"m={m!r}", f"a.phase={p!r}", "k=5.0"])
        for m, p in zip(mass.tolist(), phase.tolist(), strict=True)
    ]
    ds = xr.Dataset(
        {
            "rms_e1": (("run", "follower"), metric),
            "status": ("run", np.array(["ok"] * (n - 1) + ["failed"])),
            "cell": ("run", np.zeros(n, np.int64)),
            "overrides": ("run", np.array(overrides)),
        },
        coords={"run": np.arange(n), "follower": [1, 2, 3]},
    )
    return ds, {"metrics": ["rms_e1"], "cell_labels": ["all"]}, mass, phase


def test_drivers_find_threshold_and_circular_effects_and_not_noise():
    from phalanx.sweep._summary import drivers, spearman, strongest_drivers

    ds, attrs, mass, phase = _synthetic_store()
    table = drivers(ds, attrs)
    assert set(table.input) == {"m", "a.phase"}  # the constant k and the table are not inputs
    assert (table.n == 39).all() and len(table) == 2 * 4  # failed run out; 3 followers + mean
    ok = ds.status.values == "ok"
    by = table.set_index(["follower", "input"])
    m1 = by.loc[(1, "m")]
    assert m1.measure == "spearman" and m1.significant
    assert m1.value == pytest.approx(stats.spearmanr(mass[ok], ds.rms_e1.values[ok, 0])[0])
    assert m1.value > 0.7  # a step is monotone, not linear: rho < 1 from the noise within
    p2 = by.loc[(2, "a.phase")]
    assert p2.measure == "circular" and p2.value > 0.9 and p2.significant
    # a rank correlation with the raw angle sees much less of the same effect
    assert abs(spearman(phase[ok], ds.rms_e1.values[ok, 1])) < p2.value - 0.2
    assert not by.loc[3].significant.any()  # noise is no driver
    assert by.p_value.between(0, 1).all()
    top = strongest_drivers(table)
    assert set(zip(top.follower, top.input, strict=True)) <= {
        (1, "m"),
        (2, "a.phase"),
        ("mean", "m"),
        ("mean", "a.phase"),
    }
    assert {(1, "m"), (2, "a.phase")} <= set(zip(top.follower, top.input, strict=True))


def test_driver_p_values_and_the_bonferroni_threshold_per_cell():
    from phalanx.sweep._summary import _p_value, circular_linear, drivers

    for rho, n in ((0.3, 40), (-0.45, 12), (0.05, 250)):
        assert _p_value("spearman", rho, n) == pytest.approx(
            2 * stats.norm.sf(abs(rho) * math.sqrt(n - 1)), rel=1e-9
        )
    for r, n in ((0.3, 40), (0.6, 12)):
        assert _p_value("circular", r, n) == pytest.approx(stats.chi2.sf(n * r**2, 2), rel=1e-9)
    # R is the multiple correlation of rank(y) on (cos, sin): least squares says the same
    rng = np.random.default_rng(5)
    x, y = rng.uniform(0, 2 * np.pi, 60), rng.standard_normal(60)
    y = y + np.sin(x + 1.0)
    ry = stats.rankdata(y)
    design = np.column_stack([np.ones_like(x), np.cos(x), np.sin(x)])
    fit = design @ np.linalg.lstsq(design, ry, rcond=None)[0]
    r2 = 1 - np.sum((ry - fit) ** 2) / np.sum((ry - ry.mean()) ** 2)
    assert circular_linear(x, y) == pytest.approx(math.sqrt(r2), rel=1e-9)
    assert circular_linear(x, np.exp(3 * y)) == pytest.approx(circular_linear(x, y), rel=1e-12)
    # two cells: the same moderate effect is significant in the small cell, where the threshold
    # is 0.05 / 2 pairs, and not in the large one, where it is 0.05 / 402 (200 noise inputs)
    n = 40
    mass = np.linspace(24.0, 36.0, n)
    effect = 0.4 * stats.rankdata(mass) / n + rng.uniform(0, 1, n)
    runs = []
    for cell, extra in ((0, 0), (1, 200)):
        for k in range(n):
            ovr = [f"m={float(mass[k])!r}"]
            ovr += [f"z{j}={float(rng.standard_normal())!r}" for j in range(extra)]
            runs.append((cell, effect[k], json.dumps(ovr)))
    ds = xr.Dataset(
        {
            "rms_e1": (("run", "follower"), np.array([[r[1]] for r in runs])),
            "status": ("run", np.array(["ok"] * len(runs))),
            "cell": ("run", np.array([r[0] for r in runs])),
            "overrides": ("run", np.array([r[2] for r in runs])),
        },
        coords={"run": np.arange(len(runs)), "follower": [1]},
    )
    table = drivers(ds, {"metrics": ["rms_e1"], "cell_labels": ["small", "large"]})
    row = table[(table.input == "m") & (table.follower == 1)].set_index("cell")
    p = row.loc[0, "p_value"]
    assert row.loc[1, "p_value"] == p  # the same data in both cells
    # pairs per cell: inputs x (follower 1, mean) = 1 x 2 and 201 x 2
    assert 0.05 / 402 < p < 0.05 / 2  # between the two cells' thresholds
    assert row.loc[0, "significant"] and not row.loc[1, "significant"]


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(0, 2 * np.pi), min_size=5, max_size=30, unique=True),
    st.floats(0, 2 * np.pi),
    st.integers(0, 2**32 - 1),
)
def test_circular_linear_does_not_depend_on_the_angle_origin(angles, shift, seed):
    from phalanx.sweep._summary import circular_linear

    x = np.array(angles)
    y = np.random.default_rng(seed).standard_normal(x.size)
    r = circular_linear(x, y)
    assert math.isnan(r) or 0.0 <= r <= 1.0
    shifted = circular_linear(np.mod(x + shift, 2 * np.pi), y)
    assert (math.isnan(r) and math.isnan(shifted)) or shifted == pytest.approx(r, abs=1e-9)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.integers(-5, 5), st.floats(-1e3, 1e3)), min_size=3, max_size=30))
def test_spearman_equals_scipy(pairs):
    from phalanx.sweep._summary import spearman

    x, y = (np.array(v, float) for v in zip(*pairs, strict=True))
    want = stats.spearmanr(x, y)[0] if np.ptp(x) > 0 and np.ptp(y) > 0 else math.nan
    got = spearman(x, y)
    assert (math.isnan(got) and math.isnan(want)) or got == pytest.approx(want, abs=1e-9)
