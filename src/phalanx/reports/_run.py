"""The report of one run (result.nc) and of a comparison (a `phalanx compare` folder): the
formation plane, the time series, the metrics table with units, the resolved scenario and the
provenance. Everything is read through the public API (px.open_result, px.metrics)."""

from __future__ import annotations

import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd
import xarray as xr

from .._errors import ResultError
from . import _page
from ._figures import failure_of, followers, formation_figure, timeseries_figure
from ._page import figure_json, html_table, json_script, markup, render, with_unit

PROVENANCE = (
    ("scenario_name", "scenario"), ("status", "status"), ("failure", "failure"),
    ("t_final", "requested t_final [s]"), ("solver", "solver"), ("num_steps", "solver steps"),
    ("num_rejected_steps", "rejected steps"), ("phalanx_version", "phalanx version"),
    ("git_commit", "git commit"), ("created", "created (UTC)"),
)  # fmt: skip


def section(id: str, title: str, **kw: Any) -> dict:
    """A page section for the template: paragraphs, trusted html, figure ids, html after the
    figures, collapsible details."""
    return {"id": id, "title": title, "paragraphs": kw.get("paragraphs", ()),
            "html": kw.get("html"), "figures": kw.get("figures", ()), "after": kw.get("after"),
            "details": kw.get("details", ()), "note": kw.get("note", False)}  # fmt: skip


def provenance_html(attrs: Mapping[str, Any], keys=PROVENANCE) -> str:
    import html

    items = [
        f"<dt>{html.escape(label)}</dt><dd>{html.escape(str(attrs[key]))}</dd>"
        for key, label in keys
        if key in attrs and str(attrs[key]) != ""
    ]
    return '<dl class="prov">' + "".join(items) + "</dl>"


def check_run(ds: xr.Dataset, source: str) -> None:
    """A run report needs the variables it draws: refuse anything else with one line."""
    missing = [v for v in ("x", "y", "theta", "leader", "e1", "e2") if v not in ds]
    if "time" not in ds.dims or "robot" not in ds.dims or missing:
        raise ResultError(
            f"{source}: not a phalanx run result (missing {', '.join(missing) or 'time/robot'}); "
            "give a result.nc written by `phalanx run`, a `phalanx compare` folder or a sweep store"
        )


def metrics_table(ds: xr.Dataset, window=None) -> tuple[str, str, list[str]]:
    """(HTML table, window description, warnings) of px.metrics on the full (not decimated)
    data: one row per follower, every column with its unit."""
    import phalanx as px

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the table's own `warnings` attr lists them
        df = px.metrics(ds, window=window)
    units = df.attrs.get("units", {})
    cols = [c for c in df.columns if c != "leader"]
    rows = [
        {"robot": int(r), "leader": int(df.leader[r]), **{c: df.at[r, c] for c in cols}}
        for r in df.index
    ]
    headers = {c: with_unit(c, units.get(c, "")) for c in cols}
    table = html_table(rows, ["robot", "leader", *cols], headers, "metrics", numeric=cols)
    win = df.attrs.get("window")
    return table, (win.description if win is not None else ""), list(df.attrs.get("warnings", []))


def _failures(groups: Sequence[tuple[str, xr.Dataset]], multi: bool) -> list[dict]:
    out = []
    for label, ds in groups:
        fail = failure_of(ds)
        if fail is None:
            continue
        who = f"{label}: " if multi else ""
        where = f" Last sample: t = {float(ds.time.values[-1]):.4g} s"
        where += f", robot {fail['robot']} marked with x in the plane." if fail["robot"] else "."
        title = f"{who}the run failed." if multi else "The run failed."
        out.append({"title": title, "text": fail["text"] + "." + where})
    return out


def _plot_sections(groups: Sequence[tuple[str, xr.Dataset]]) -> tuple[list[dict], dict]:
    plane = formation_figure(groups)
    series = timeseries_figure(groups)
    if len(groups) > 1:
        _follower_menu(series, followers(groups[0][1]))
    figures = {"formation": figure_json(plane), "timeseries": figure_json(series)}
    n_points = max(ds.sizes["time"] for _, ds in groups)
    sections = [
        section("plane", "Formation in the plane", figures=["formation"], note=True, paragraphs=[
            "Drag the slider or press play: robots are triangles pointing along their heading "
            "(black: the root leader), leader-follower links are grey, red while the follower's "
            "link is attacked (false data in what it received, or a denial-of-service or "
            "replay window open); trails show the last 5 s, faint lines the whole path. Slider "
            "steps are stored samples."]),
        section("series", "Time series", figures=["timeseries"], note=True, paragraphs=[
            "All panels share one time axis: zoom in one and the others follow; the dotted line "
            "follows the slider above. Solid / dashed tell the two signals of a panel apart. "
            f"Long traces are thinned for display to at most {_page.DISPLAY_POINTS} points (min "
            f"and max per bucket, of {n_points} stored samples); the tables use every sample."]),
    ]  # fmt: skip
    return sections, figures


def _follower_menu(fig, robots: list[int]) -> None:
    """Buttons that show one follower at a time (plotly's restyle; no page code needed)."""
    metas = [tr["meta"] for tr in fig["data"]]
    buttons = [{"label": "all followers", "method": "restyle", "args": [{"visible": True}]}]
    for r in robots:
        vis = [m["robot"] == r for m in metas]
        buttons.append({"label": f"follower {r}", "method": "restyle", "args": [{"visible": vis}]})
    fig["layout"]["updatemenus"] = [
        {
            "type": "dropdown",
            "buttons": buttons,
            "x": 1.0,
            "xanchor": "right",
            "y": 1.0,
            "yanchor": "bottom",
        }
    ]


def run_report(ds: xr.Dataset, out: Path, source: str, window=None) -> Path:
    check_run(ds, source)
    groups = [(str(ds.attrs.get("scenario_name", "run")), ds)]
    sections, figures = _plot_sections(groups)
    table, win, notes = metrics_table(ds, window)
    t = ds.time.values
    status = ds.attrs.get("status", "ok")
    sections.append(section(
        "metrics", "Metrics", html=markup('<div class="scroll">' + table + "</div>"),
        paragraphs=[f"Per follower, over {win}. Formulas: docs/results.md (Metrics); "
                    "'-': not determined or not defined.", *notes]))  # fmt: skip
    sections.append(section(
        "scenario", "Scenario",
        details=[{"summary": "the resolved scenario (TOML; re-run it with phalanx run FILE)",
                  "text": ds.attrs.get("scenario", "(not stored)")}]))  # fmt: skip
    sections.append(section("provenance", "Provenance", html=markup(provenance_html(ds.attrs))))
    return render(
        out,
        kind="run",
        figures=figures,
        sections=sections,
        failures=_failures(groups, False),
        title=f"{groups[0][0]}: run report",
        subtitle=f"{len(followers(ds))} followers, {ds.sizes['robot']} robots, t in "
        f"[{float(t[0]):g}, {float(t[-1]):g}] s, status {status}; from {source}",
        created=ds.attrs.get("created", ""),
        data_json=markup(json_script({"kind": "run"})),
    )


# ----------------------------------------------------------------- comparison
def read_compare_folder(folder: Path) -> tuple[dict[str, xr.Dataset], pd.DataFrame, str]:
    """(results by controller, metrics.csv, report.md text) of a `phalanx compare` folder."""
    import phalanx as px

    try:
        frame = pd.read_csv(folder / "metrics.csv", dtype={"robot": str})
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ResultError(f"{str(folder)!r}: metrics.csv cannot be read ({exc})") from None
    if "controller" not in frame.columns:
        raise ResultError(f"{str(folder)!r}: metrics.csv has no 'controller' column")
    results: dict[str, xr.Dataset] = {}
    for kind in dict.fromkeys(frame.controller.astype(str)):
        path = folder / kind / "result.nc"
        if not path.is_file():
            raise ResultError(
                f"{str(folder)!r}: {kind}/result.nc is missing (named in metrics.csv)"
            )
        results[kind] = px.open_result(path)
    text = (folder / "report.md").read_text(encoding="utf-8")
    return results, frame, text


def findings_of(markdown: str) -> tuple[list[str], list[str]]:
    """(header paragraphs, findings paragraphs) of report.md, as plain text."""
    blocks = re.split(r"\n\s*\n", markdown)
    head, finds, where = [], [], "head"
    for block in blocks:
        b = block.strip()
        if b.startswith("## "):
            where = "findings" if b.lower().startswith("## findings") else "other"
            continue
        if b.startswith("# ") or not b:
            continue
        if where == "head":
            head.append(b.replace("`", ""))
        elif where == "findings":
            finds.append(b.replace("`", ""))
    return head, finds


def _compare_tables(frame: pd.DataFrame, units: Mapping[str, str]) -> tuple[str, str, str]:
    skip = {"controller", "robot", "status", "window_start", "window_end"}
    cols = [c for c in frame.columns if c not in skip]
    # metrics.csv names the peaks of the errors peak_e*, px.metrics max_e*: the same unit
    headers = {c: with_unit(c, units.get(c) or units.get(c.replace("peak_", "max_"), ""))
               for c in cols}  # fmt: skip

    def table(rows: pd.DataFrame, keys: list[str], tid: str) -> str:
        recs = [dict(zip(rows.columns, r, strict=True)) for r in rows.itertuples(index=False)]
        return '<div class="scroll">' + html_table(recs, keys + cols, headers, tid, cols) + "</div>"

    robot = frame.robot.astype(str)
    per = frame[~robot.isin(["mean", "max"])]
    return (
        table(frame[robot == "mean"], ["controller", "status"], "metrics-mean"),
        table(frame[robot == "max"], ["controller", "status"], "metrics-max"),
        table(per, ["controller", "robot", "status"], "metrics"),
    )


def compare_report(
    results: Mapping[str, xr.Dataset],
    frame: pd.DataFrame,
    markdown: str,
    out: Path,
    source: str,
    title: str = "controller comparison",
    findings: list[str] | None = None,
) -> Path:
    import phalanx as px

    for kind, ds in results.items():
        check_run(ds, f"{source}: {kind}")
    groups = list(results.items())
    sections, figures = _plot_sections(groups)
    head, finds = findings_of(markdown)
    finds = findings if findings is not None else finds
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        units = px.metrics(groups[0][1]).attrs.get("units", {})
    mean, worst, per = _compare_tables(frame, units)
    win = ""
    if {"window_start", "window_end"} <= set(frame.columns) and len(frame):
        t0, t1 = float(frame.window_start.iloc[0]), float(frame.window_end.iloc[0])
        win = f" Analysis window: t in [{t0:g}, {t1:g}] s."
    sections.insert(0, section("findings", "Findings", paragraphs=finds or ["(no findings text)"]))
    sections.append(section(
        "metrics", "Metrics (metrics.csv)", html=markup(mean),
        paragraphs=["Formation mean over followers, every metric of metrics.csv." + win],
        details=[{"summary": "worst follower (max)", "html": markup(worst)},
                 {"summary": "per follower", "html": markup(per)}]))  # fmt: skip
    sections.append(section(
        "scenario", "Runs and scenarios", paragraphs=head,
        details=[{"summary": f"{k}: resolved scenario ({ds.attrs.get('status', 'ok')})",
                  "text": ds.attrs.get("scenario", "")} for k, ds in groups]))  # fmt: skip
    first = groups[0][1].attrs
    sections.append(section("provenance", "Provenance", html=markup(provenance_html(first))))
    t_end = max(float(ds.time.values[-1]) for _, ds in groups)
    name = first.get("scenario_name", "comparison")
    return render(
        out, kind="compare", figures=figures, sections=sections,
        failures=_failures(groups, True), title=f"{name}: {title}",
        subtitle=f"{', '.join(results)}; {len(followers(groups[0][1]))} followers, "
        f"{t_end:g} s; from {source}",
        created=first.get("created", ""), data_json=markup(json_script({"kind": "compare"})),
    )  # fmt: skip


# ----------------------------------------------------------------- attack folder
def read_attack_folder(folder: Path) -> dict[str, xr.Dataset]:
    """The runs of a `phalanx attack` folder: "KIND: found" / "KIND: best sinusoid" /
    "KIND: scenario" -> that controller's run under that attack (KIND/*.nc)."""
    import phalanx as px

    from ..attack._report import REPLAY_FILES

    results: dict[str, xr.Dataset] = {}
    for history in sorted(folder.glob("*/attack.nc")):
        kind = history.parent
        missing = [f for f in REPLAY_FILES.values() if not (kind / f).is_file()]
        if missing:
            raise ResultError(
                f"{str(folder)!r}: {kind.name}/ has no {', '.join(missing)} (the runs the report "
                "shows; an older `phalanx attack` did not write them: run it again)"
            )
        for name, file in REPLAY_FILES.items():
            results[f"{kind.name}: {name}"] = px.open_result(kind / file)
    return results


def attack_report(folder: Path, out: Path, source: str, window=None) -> Path:
    """A `phalanx attack` folder's report: each controller under its found attack, the best
    sinusoid and the scenario's attack, overlaid; report.md's comparison as the findings."""
    from ..analysis._report import metrics_frame

    results = read_attack_folder(folder)
    markdown = (folder / "report.md").read_text(encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        frame = metrics_frame(results, window=window)
    table = markdown.split("## The found attack against the baselines")[-1].split("\n## ")[0]
    rows = [line.strip("| ").split(" | ") for line in table.splitlines() if line.startswith("| ")]
    findings = [  # the table's rows but its header (its rule starts "|---")
        f"{r[0]}, {r[1]}: {r[2]} (found / this: {r[3]})" for r in rows[1:] if len(r) >= 4
    ]
    return compare_report(results, frame, markdown, out, source,
                          title="worst-case attacks", findings=findings)  # fmt: skip
