"""Sweeps end to end: replay bit for bit, invariance to workers and chunk size, failures kept,
summaries, resume refusal, CLI. Tiny runs (1 s of paper-sine) sharing one compiled structure per
guard setting; the compiled programs come from JAX's persistent cache after the first test run."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import typer
from scipy import stats
from typer.testing import CliRunner

from phalanx.cli._sweep import register
from phalanx.sweep import _store as store
from phalanx.sweep._replay import replay
from phalanx.sweep._runner import SweepRefused, run_sweep
from phalanx.sweep._spec import SweepError, SweepFileError, load_sweep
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
    # per-run overrides are stored: a run IS a scenario; the draws are numbers
    ovr = list(ds.overrides.sel(run=4).values)
    assert ovr[0] == "robots[1].velocity=[60.0, 0.0]" and any("params.m_b" in o for o in ovr)
    plan = load_sweep(inline_store.parent / "tiny.toml")
    np.testing.assert_array_equal(ds.draw.sel(run=4).values, plan.draws(4))
    assert list(ds.input.values) == list(plan.inputs)
    assert f"{plan.inputs[0]}={plan.draws(4)[0]!r}" in ovr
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
    """Two dask worker processes with chunks of one run: the inline store's values, bit for bit
    (chunks of two there; one cluster here, since each costs its workers' compilation)."""
    ref = store.open_runs(inline_store)
    plan = load_sweep(write_sweep(tmp_path, 1, name="s2.toml"))
    out = tmp_path / "store2"
    report = run_sweep(plan, out, workers=2)
    assert not report.task_errors
    ds = store.open_runs(out)
    assert list(ds.run.values) == list(range(N_RUNS))
    assert len(store.completed_chunks(out, plan.chunks_per_cell)) == plan.n_chunks
    assert plan.n_chunks == 2 * 3  # chunks never straddle two cells
    for m, b in metric_bits(ds).items():
        np.testing.assert_array_equal(b, metric_bits(ref)[m], err_msg=m)
    np.testing.assert_array_equal(store.bits(ds.trace_e2), store.bits(ref.trace_e2))
    assert list(ds.status.values) == list(ref.status.values)
    assert list(ds.error.values) == list(ref.error.values)
    np.testing.assert_array_equal(ds.overrides.values, ref.overrides.values)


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


def test_confidence_interval_is_scipys_student_t():
    for dof in (1, 2, 3, 4, 5, 10, 30, 31, 100, 1000):  # the old table ended at 30
        assert t_quantile_975(dof) == stats.t.ppf(0.975, dof)
    x = np.array([1.0, 2.0, np.nan, 3.0, 7.5])
    n, m, lo, hi = mean_ci(x)
    ok = x[np.isfinite(x)]
    want = stats.t.interval(0.95, ok.size - 1, loc=ok.mean(), scale=stats.sem(ok))
    assert n == 4 and m == ok.mean()
    assert (lo, hi) == pytest.approx(want, rel=1e-13)
    assert mean_ci(np.array([2.0]))[2:] == pytest.approx((math.nan, math.nan), nan_ok=True)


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
    res = cli("sweep", str(bad), "--out", str(tmp_path / "o"))
    assert res.exit_code == 2 and "Traceback" not in res.output
    lines = res.stderr.strip().splitlines()  # every problem, one per line
    assert lines[0].startswith("error: ") and len(lines) == 2, res.stderr
    assert "bad.toml: samples:" in res.stderr and "bad.toml: random.x.y" in res.stderr
    assert not (tmp_path / "o").exists()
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
    with pytest.raises(SweepFileError) as exc:
        load_sweep(bad)
    assert isinstance(exc.value, SweepError)
    text = str(exc.value)
    assert f"{bad}: samples:" in text and "unknown key 'foo'" in text
    assert "random.robots[*].params.m_b.std" in text
    paths = {p.path for p in exc.value.problems}
    assert paths == {"samples", "foo", "random.robots[*].params.m_b.std"}, paths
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
    """The bundled paper-mc: 1000 runs, one grid cell per controller kind, the same draws in
    every cell, labels that name the kind, and each cell's first run is a valid scenario."""
    from phalanx.scenario._load import load_scenario

    plan = load_sweep("paper-mc")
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
    """The bundled chattering sweep: run k of its eps = 0.5 cell is run k of paper-mc (same
    draws, so docs/findings.md can compare the two stores run by run), and its metrics are
    valid."""
    from phalanx.analysis._metrics import RUN_METRICS
    from phalanx.scenario._load import load_scenario

    plan, mc = load_sweep("chattering"), load_sweep("paper-mc")
    assert plan.n_runs == 200
    assert [plan.cell_label(c) for c in range(2)] == ["controller.eps=0.5", "controller.eps=2.0"]
    for k in (0, 17, 99):
        assert plan.overrides(k)[1:] == mc.overrides(k)[1:] == plan.overrides(100 + k)[1:]
    assert set(plan.spec.metrics) <= set(RUN_METRICS)
    assert load_scenario(plan.spec.base, plan.overrides(100)).controller.eps == 2.0
    damping = load_sweep("damping-f4")  # the intervention of the same section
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
        'base = "paper-sine"\nset = ["sim.t_final=3.0"]\nsamples = 2\nmetrics_t_start = 0.5\n'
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
    assert (ds.hf_tau.values < 1).all()  # a 2.5 s window resolves frequencies below 1 Hz
    assert (ds.f_tau.values > 1).all()  # the dominant frequency above the cutoff
    assert replay(tmp_path / "store", 0).identical
    sweep.write_text(sweep.read_text().replace('"a_hat_v_max"', '"a_hat_max"'))
    with pytest.raises(SweepFileError, match=r"unknown metric.*a_hat_max.*available: rms_e1"):
        load_sweep(sweep)  # found when the file is read, before anything runs
