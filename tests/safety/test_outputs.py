"""Obstacles and contacts in what a run writes: the trajectory figure, the HTML report's plane,
the `phalanx run` summary."""

from __future__ import annotations

import json

from matplotlib.patches import Circle
from typer.testing import CliRunner

import phalanx as px
from phalanx.cli import app
from phalanx.reports._figures import formation_figure

from .test_filter import SAME_PLACE, scenario


def test_figures_and_the_report_draw_the_obstacles_and_the_contacts():
    ds = px.simulate(scenario({**SAME_PLACE, "sim.t_final": 6.0}, drop=("safety",)))
    assert px.collisions(ds)
    fig = px.plots.trajectories(ds)
    ax = fig.axes[0]
    assert any(isinstance(p, Circle) for p in ax.patches)  # the disc
    labels = [line.get_label() for line in ax.lines]
    assert any(label.startswith("contacts (") for label in labels)
    shapes = formation_figure([("run", ds)])["layout"]["shapes"]
    assert [s["type"] for s in shapes] == ["circle", "path"]  # the disc, the wall


def test_phalanx_run_reports_the_runs_safety(tmp_path):
    path = tmp_path / "scn.toml"
    path.write_text(scenario({"sim.t_final": 1.0}).to_toml())
    out = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "run"), "--json",
                                   "--no-figures", "--quiet"])  # fmt: skip
    assert out.exit_code == 0, out.output
    summary = json.loads(out.output)["safety"]
    assert summary["contacts"] == 0 and summary["min_distance"] > 0
    assert summary["filter_effort"] is not None


def test_a_bad_obstacle_is_one_line_and_exit_2(tmp_path):
    path = tmp_path / "bad.toml"
    text = scenario().to_toml().replace("    2.0,\n    -2.2,\n", "    -3.0,\n    1.2,\n")
    assert text != scenario().to_toml()  # the disc now covers robot 1's start
    path.write_text(text)
    out = CliRunner().invoke(app, ["validate", str(path)])
    assert out.exit_code == 2
    lines = [line for line in out.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "robot 1 starts inside obstacle 0" in lines[0], out.output
