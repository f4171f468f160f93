"""The reports, first as files (self-contained, of a mailable size, tables from the full data
whatever the display decimation, failed runs explained, the CLI's one-line errors), then as a
person uses them, in a real headless Chromium with the network off: they load from file://
without console errors, the slider moves the robots to their stored positions, hovering shows a
value with its unit, clicking a sweep run drills down, and every kind renders (a screenshot,
kept in the test's tmp_path, that is not blank).

One module, so that `pytest -n 2 --dist loadfile` builds the shared fixtures once.
"""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
import typer
import xarray as xr
from typer.testing import CliRunner

import phalanx as px
from phalanx.cli._report import register
from phalanx.reports import _page, report

from . import _browser, _html

pytestmark = pytest.mark.timeout(300)

PANEL_SIGNALS = {"e1": 1, "e2": 1, "tau": 2, "a_hat_v": 2, "a_hat_w": 2, "rbf": 2, "v": 2, "w": 2}


def test_self_contained(reports):
    from plotly.offline import get_plotlyjs

    banner = get_plotlyjs()[:200]
    for kind, page in reports.items():
        text = page.read_text(encoding="utf-8")
        tags = _html.parse(page).tags
        scripts = [a for t, a in tags if t == "script"]
        assert not any("src" in a for a in scripts), kind  # every script inline
        links = [a.get("href", "") for t, a in tags if t in ("link", "img", "iframe")]
        assert not any(h.startswith(("http:", "https:", "//")) for h in links), kind
        assert text.count(banner) == 1, f"{kind}: plotly.js embedded once"
        assert not re.search(r"<script[^>]+src=", text), kind


def test_size(reports):
    plotly_js = len(_page_plotly())
    for kind, page in reports.items():
        extra = page.stat().st_size - plotly_js
        assert extra < 2_500_000, f"{kind}: {extra / 1e6:.1f} MB beside plotly.js"


def _page_plotly() -> str:
    from plotly.offline import get_plotlyjs

    return get_plotlyjs()


def test_decimate_keeps_the_envelope():
    t = np.linspace(0, 80, 8001)
    y = np.sin(t)
    y[4321] = 25.0  # a one-sample spike survives, as chattering would
    y[100:120] = np.nan
    tx, yx = _page.decimate(t, y, 400)
    assert len(tx) <= 402 and tx[0] == 0 and tx[-1] == 80
    assert np.nanmax(yx) == 25.0 and np.nanmin(yx) == np.nanmin(y)
    assert np.all(np.diff(tx) > 0)
    short = np.arange(10.0)
    assert _page.decimate(short, short, 400)[0] is short


def test_tables_are_exact_whatever_the_display(run_nc, tmp_path, monkeypatch):
    """Display decimation on (40 points a trace), the metrics table still holds px.metrics of
    the full data, bit for bit (the exact value is each cell's data-value)."""
    monkeypatch.setattr(_page, "DISPLAY_POINTS", 40)
    page = report(run_nc, tmp_path / "r.html")
    ds = px.open_result(run_nc)
    fig = _html.figures(page)["timeseries"]
    assert all(len(_typed(tr["x"])) <= 42 for tr in fig["data"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        table = px.metrics(ds)
    rows = [c for c in _html.parse(page).cells if c["table"] == "metrics"]
    assert [int(r["robot"]) for r in rows] == list(table.index)
    for r in rows:
        for col in table.columns.drop("leader"):
            assert r[col] == repr(float(table.at[int(r["robot"]), col])), col


def _typed(spec) -> np.ndarray:
    """A plotly array: a list, or a typed array `{dtype, bdata}` (base64, little-endian)."""
    import base64

    if isinstance(spec, dict):
        return np.frombuffer(base64.b64decode(spec["bdata"]), dtype="<" + spec["dtype"])
    return np.asarray(spec, float)


def test_run_panels_and_units(reports, run_nc):
    ds = px.open_result(run_nc)
    n_followers = int((ds.leader >= 0).sum())
    figs = _html.figures(reports["run"])
    assert _html.per_panel(figs["timeseries"]) == {
        k: n_followers * n for k, n in PANEL_SIGNALS.items()
    }
    text = reports["run"].read_text(encoding="utf-8")
    for header in ("rms_e1 [m]", "rms_e2 [rad]", "peak_tau [N m]", "a_hat_v_max [m/s]"):
        assert f"<th>{header}</th>" in text
    assert "git commit" in text and ds.attrs["git_commit"] in text
    assert "<summary>the resolved scenario" in text
    frames = figs["formation"]["frames"]
    assert 2 <= len(frames) <= 200


def test_failed_run_says_where_and_why(reports, failed_nc):
    ds = px.open_result(failed_nc)
    assert ds.attrs["status"] == "failed"
    page = reports["failed"]
    text = page.read_text(encoding="utf-8")
    assert 'data-role="failure"' in text and "The run failed." in text
    assert ds.attrs["failure"].replace("—", "&#8212;") in text or ds.attrs["failure"] in text
    figs = _html.figures(page)
    marks = [tr for tr in figs["formation"]["data"] if tr["meta"].get("role") == "failure"]
    assert len(marks) == 1
    k = ds.sizes["time"] - 1
    robot = int(re.match(r"robot (\d+)", ds.attrs["failure"]).group(1))
    assert marks[0]["x"] == [float(ds.x.sel(robot=robot).values[k])]
    t_fail = float(re.search(r"at t = ([0-9.eE+-]+) s", ds.attrs["failure"]).group(1))
    slider = figs["formation"]["layout"]["sliders"][0]
    assert slider["active"] == len(slider["steps"]) - 1  # it opens where the run failed
    lines = figs["timeseries"]["layout"]["shapes"]
    assert any(abs(s["x0"] - t_fail) < 1e-9 for s in lines[1:])


def test_compare_page(reports, compare_dir):
    import pandas as pd

    frame = pd.read_csv(compare_dir / "metrics.csv", dtype={"robot": str})
    kinds = list(dict.fromkeys(frame.controller))
    n_followers = (~frame.robot.isin(["mean", "max"])).sum() // len(kinds)
    page = reports["compare"]
    figs = _html.figures(page)
    assert _html.per_panel(figs["timeseries"]) == {
        k: len(kinds) * n_followers * n for k, n in PANEL_SIGNALS.items()
    }
    groups = {tr["meta"]["group"] for tr in figs["timeseries"]["data"]}
    assert groups == set(kinds)
    text = page.read_text(encoding="utf-8")
    findings = (compare_dir / "report.md").read_text().split("## Findings", 1)[1].split("##")[0]
    first = findings.strip().split(";")[0].replace("`", "")
    assert first in text
    means = [c for c in _html.parse(page).cells if c["table"] == "metrics-mean"]
    want = frame[frame.robot == "mean"].set_index("controller")
    for row in means:
        assert row["rms_e1"] == repr(float(want.at[row["controller"], "rms_e1"]))


def test_sweep_page(reports, sweep_store):
    runs = px.open_sweep(sweep_store)
    data = _html.data(reports["sweep"])
    assert set(data["runs"]) == {str(int(r)) for r in runs.run.values}
    for key, entry in data["runs"].items():
        assert entry["command"].startswith(f"phalanx replay {sweep_store} {key} --out ")
        assert len(entry["traces"]) == 2 * runs.sizes["follower"]  # e1, e2 per follower
        got = np.array(entry["metrics"]["rms_e1"], float)
        np.testing.assert_array_equal(got, runs.rms_e1.sel(run=int(key)).values)
    figs = _html.figures(reports["sweep"])
    assert {"cells", "histograms", "runs"} <= set(figs)
    summary = px.summarize_sweep(sweep_store).table
    means = _typed(figs["cells"]["data"][0]["y"])
    expected = summary[summary.metric == "rms_e1"]["mean"].to_numpy()
    np.testing.assert_allclose(means, expected)


def test_sweep_runs_without_traces_or_failed(sweep_store):
    """A store without traces gives each run its stored metrics only; a failed run is a cross
    whose drill-down carries its error (the store's runs, relabelled in memory)."""
    from phalanx.reports._sweep import drill_down, runs_figure

    runs = px.open_sweep(sweep_store)
    bare = runs.drop_vars([v for v in runs.data_vars if str(v).startswith("trace_")])
    payload, _ = drill_down(bare, str(sweep_store), ["rms_e1"])
    assert all(r["traces"] is None and len(r["metrics"]["rms_e1"]) == 4
               for r in payload["runs"].values())  # fmt: skip
    status = runs.status.values.astype(object)
    status[1] = "failed"
    error = runs.error.values.astype(object)
    error[1] = "robot 2: state — is not finite (NaN or inf) at t = 1.5 s"
    broken = runs.assign(status=("run", status.astype(str)), error=("run", error.astype(str)))
    fig = runs_figure(broken, "rms_e1", list(runs.attrs["cell_labels"]))
    crosses = [tr for tr in fig.data if tr.meta["role"] == "failed"]
    assert len(crosses) == 1 and list(crosses[0].customdata) == [int(runs.run.values[1])]
    payload, _ = drill_down(broken, str(sweep_store), ["rms_e1"])
    entry = payload["runs"][str(int(runs.run.values[1]))]
    assert entry["status"] == "failed" and "not finite" in entry["error"]


def test_default_locations(run_nc, compare_dir, sweep_store):
    from phalanx.reports import _default_out, _kind

    assert report(run_nc) == run_nc.parent / "report.html"
    assert _default_out(run_nc.parent, _kind(run_nc.parent)) == run_nc.parent / "report.html"
    assert _default_out(compare_dir, _kind(compare_dir)) == compare_dir / "report.html"
    assert _kind(sweep_store) == "sweep"
    assert _default_out(sweep_store, "sweep") == sweep_store / "summary" / "report.html"


def test_dataset_in_memory(run_nc, tmp_path):
    ds = px.open_result(run_nc)
    assert report(ds, tmp_path / "mem.html").stat().st_size > 1_000_000
    with pytest.raises(px.ResultError, match="not a phalanx run result"):
        report(xr.Dataset({"a": ("t", [1.0])}), tmp_path / "x.html")


def test_an_unwritable_target_is_one_error_and_leaves_no_partial_file(run_nc, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    with pytest.raises(px.PhalanxError, match="cannot create the folder"):
        report(run_nc, blocker / "report.html")
    out = report(run_nc, tmp_path / "r.html")  # written under a temporary name, then renamed
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file", "r.html"]
    assert out.read_text(encoding="utf-8").rstrip().endswith("</html>")


def _app() -> typer.Typer:
    app = typer.Typer(pretty_exceptions_enable=False, rich_markup_mode=None)

    @app.callback()
    def _main() -> None:
        """The test app."""

    register(app)
    return app


@pytest.mark.parametrize(
    "case", ["missing", "toml", "folder", "not-netcdf", "not-phalanx", "zarr", "compare"]
)
def test_cli_bad_input_is_one_line(tmp_path, case):
    target = {
        "missing": tmp_path / "nope.nc",
        "toml": tmp_path / "a.toml",
        "folder": tmp_path,
        "not-netcdf": tmp_path / "bad.nc",
        "not-phalanx": tmp_path / "other.nc",
        "zarr": tmp_path / "other.zarr",
        "compare": tmp_path / "cmp",
    }[case]
    if case == "zarr":  # a Zarr group, but not a sweep store
        target.mkdir()
        (target / "zarr.json").write_text('{"zarr_format": 3, "node_type": "group"}')
    if case == "compare":  # a compare folder whose metrics.csv is empty
        target.mkdir()
        (target / "metrics.csv").write_text("")
        (target / "report.md").write_text("# nothing\n")
    if case == "toml":
        target.write_text('name = "x"\n')
    if case == "not-netcdf":
        target.write_text("not a netcdf file")
    if case == "not-phalanx":
        xr.Dataset({"a": ("t", np.arange(3.0))}).to_netcdf(target, engine="h5netcdf")
    result = CliRunner().invoke(_app(), ["report", str(target)])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), result.output


def test_cli_writes(run_nc, tmp_path):
    out = tmp_path / "cli.html"
    result = CliRunner().invoke(_app(), ["report", str(run_nc), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.is_file() and result.output.startswith(f"wrote: {out} (")
    bad = CliRunner().invoke(_app(), ["report", str(run_nc), "--window", "50:60"])
    assert bad.exit_code == 2 and bad.output.startswith("error: analysis window")


# ----------------------------------------------------------------- in the browser


@pytest.fixture(scope="session")
def driver():
    """One browser for every test (session-scoped, so a missing one skips before any fixture
    simulates)."""
    d = _browser.start()
    yield d
    d.quit()


def _ensure(driver, page) -> None:
    """Load `page` unless it is the page already open (a load costs seconds here)."""
    if driver.current_url != page.resolve().as_uri():
        _browser.load(driver, page)


def _move(driver, gd_id: str, trace: int, point: int, click: bool = False) -> None:
    """Put the mouse (a real pointer event) on point `point` of trace `trace` of a plot."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.actions.action_builder import ActionBuilder

    xy = driver.execute_script(
        """const gd = document.getElementById(arguments[0]);
        const tr = gd._fullData[arguments[1]], i = arguments[2];
        const xa = gd._fullLayout[tr.xaxis.replace('x', 'xaxis')];
        const ya = gd._fullLayout[tr.yaxis.replace('y', 'yaxis')];
        const x = tr.x[i], y = tr.y[i];
        const r = gd.getBoundingClientRect();
        const px = r.left + window.scrollX + xa._offset + xa.l2p(x);
        const py = r.top + window.scrollY + ya._offset + ya.l2p(y);
        window.scrollTo(0, py - window.innerHeight / 2);
        const r2 = gd.getBoundingClientRect();
        return [r2.left + xa._offset + xa.l2p(x), r2.top + ya._offset + ya.l2p(y)];""",
        gd_id, trace, point,
    )  # fmt: skip
    actions = ActionBuilder(driver)
    actions.pointer_action.move_to_location(round(xy[0]), round(xy[1]))
    if click:
        actions.pointer_action.click()
    actions.perform()
    ActionChains(driver).pause(0.3).perform()


def test_traces_per_panel(driver, reports, run_nc):
    _ensure(driver, reports["run"])
    counts = driver.execute_script(
        """const c = {};
        for (const tr of document.getElementById('timeseries').data)
            c[tr.meta.panel] = (c[tr.meta.panel] || 0) + 1;
        return c;"""
    )
    n = int((px.open_result(run_nc).leader >= 0).sum())
    signals = {"e1": 1, "e2": 1, "tau": 2, "a_hat_v": 2, "a_hat_w": 2, "rbf": 2, "v": 2, "w": 2}
    assert counts == {k: n * s for k, s in signals.items()}


def test_slider_moves_the_robots(driver, reports, run_nc):
    from selenium.webdriver.common.action_chains import ActionChains

    ds = px.open_result(run_nc)
    _ensure(driver, reports["run"])
    robots_js = """const gd = document.getElementById('formation');
        const i = gd.data.findIndex((t) => t.meta.role === 'robots');
        const s = gd._fullLayout.sliders[0];
        return [Array.from(gd.data[i].x), Array.from(gd.data[i].y), s.active,
                s.steps[s.active].value];"""
    x0, _, active0, _ = driver.execute_script(robots_js)
    assert active0 == 0
    rail = driver.find_element("css selector", "#formation .slider-rail-rect")
    driver.execute_script("arguments[0].scrollIntoView({block: 'center'})", rail)
    width = rail.size["width"]
    for fraction in (0.55, 0.9):
        ActionChains(driver).move_to_element_with_offset(
            rail, int(width * (fraction - 0.5)), 0
        ).click().pause(0.4).perform()
        x, y, active, name = driver.execute_script(robots_js)
        assert active > 0
        k = int(np.argmin(np.abs(ds.time.values - float(name))))
        np.testing.assert_allclose(x, ds.x.values[k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(y, ds.y.values[k], rtol=0, atol=1e-12)
        assert not np.allclose(x, x0)
    cursor = driver.execute_script(
        "return document.getElementById('timeseries').layout.shapes[0].x0"
    )
    assert cursor == pytest.approx(float(name))


def test_hover_shows_value_with_unit(driver, reports, run_nc):
    ds = px.open_result(run_nc)
    _ensure(driver, reports["run"])
    trace = driver.execute_script(
        """return document.getElementById('timeseries').data.findIndex(
            (t) => t.meta.panel === 'e1' && t.meta.robot === 3);"""
    )
    n = driver.execute_script(
        "return document.getElementById('timeseries')._fullData[arguments[0]].x.length", trace
    )
    _move(driver, "timeseries", trace, n // 3)
    text = driver.execute_script(
        "return Array.from(document.querySelectorAll('#timeseries .hoverlayer .hovertext'))"
        ".map((e) => e.textContent).join('|')"
    )
    m = re.search(r"t = ([0-9.]+) s.*e1 = (-?[0-9.e+-]+) m\b", text)
    assert m, text
    t, value = float(m.group(1)), float(m.group(2))
    stored = float(ds.e1.sel(robot=3).sel(time=t, method="nearest"))
    assert value == pytest.approx(stored, rel=1e-3, abs=1e-4)
    assert "robot 3" in text


@pytest.mark.parametrize("kind", ["run", "compare", "sweep"])
def test_loads_offline_and_renders(driver, reports, kind, tmp_path):
    _ensure(driver, reports[kind])
    assert _browser.severe(driver) == []
    n_plots = driver.execute_script("return document.querySelectorAll('.plot .main-svg').length")
    assert n_plots >= 2
    fetched = driver.execute_async_script(
        """const done = arguments[0];
        fetch("https://cdn.plot.ly/plotly-latest.min.js").then(() => done("fetched"),
                                                                () => done("blocked"));"""
    )
    assert fetched == "blocked"  # the page could not have loaded anything from the network
    _browser.severe(driver)  # drain the log: the refused fetch is logged as an error
    shot = _browser.screenshot(driver, tmp_path / f"report-{kind}.png")
    colours, spread = _browser.not_blank(shot)
    assert colours > 40 and spread > 5.0, (colours, spread)


def test_sweep_click_drills_down(driver, reports, sweep_store):
    runs = px.open_sweep(sweep_store)
    _ensure(driver, reports["sweep"])
    _move(driver, "runs", 1, 0, click=True)
    run = driver.execute_script("return document.getElementById('runs')._fullData[1].customdata[0]")
    detail = driver.find_element("id", "run-detail")
    command = detail.find_element("css selector", ".run-command").text
    assert command.startswith(f"phalanx replay {sweep_store} {run} --out ")
    assert detail.get_attribute("data-run") == str(run)
    n_traces = driver.execute_script("return document.getElementById('run-traces').data.length")
    assert n_traces == 2 * runs.sizes["follower"]
    rows = detail.find_elements("css selector", ".run-metrics tbody tr")
    assert len(rows) == len(runs.attrs["metrics"])
    assert _browser.severe(driver) == []
