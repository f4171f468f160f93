"""FigureOptions (format, dpi, paper/screen style, titles) for the figures of one run and of a
comparison, and the readability fixes: Fig. 4's per-follower line styles, Fig. 8's m/s and
rad/s on axes of their own. On small synthetic results (tests/test_plots.py), no simulation."""

from __future__ import annotations

import io
import itertools
import pathlib

import matplotlib as mpl
import numpy as np
import pytest
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from PIL import Image

import phalanx as px
from phalanx import PlotError
from phalanx.io import _compare_figures as cmp
from phalanx.io import _figures as figs
from phalanx.io._figures import FigureOptions
from test_plots import N_FOLLOWERS, synthetic_result

PAPER, SCREEN = FigureOptions(), FigureOptions(style="screen")
FORMATS = ("png", "pdf", "svg")


def _is_format(data: bytes, fmt: str) -> bool:
    if fmt == "png":
        return data.startswith(b"\x89PNG\r\n\x1a\n")
    if fmt == "pdf":
        return data.startswith(b"%PDF-")
    return data.lstrip().startswith(b"<?xml") and b"<svg" in data[:400]


@pytest.fixture(scope="module")
def ds() -> xr.Dataset:
    return synthetic_result(n_time=80)


@pytest.fixture(scope="module")
def impulse_ds() -> xr.Dataset:
    return synthetic_result(n_time=80, impulse=True)


@pytest.fixture
def few_figures(monkeypatch: pytest.MonkeyPatch) -> None:
    """Writers that draw Fig. 4 only (and two comparison figures): what the option tests need,
    at a fraction of the time (a PDF with its embedded fonts takes ~2 s a figure)."""
    monkeypatch.setattr(figs, "FIGURES", {"fig4_formation_errors": figs.formation_errors})
    monkeypatch.setattr(cmp, "FIGURES", {k: cmp.FIGURES[k] for k in ("errors", "trajectories")})


def _families(texts) -> set[str]:
    return {fam for t in texts for fam in t.get_fontfamily()}


# ------------------------------------------------------------------ the options themselves
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"format": "jpg"}, "format must be one of png, pdf, svg; got 'jpg'"),
        ({"dpi": 0}, "dpi must be a whole number from 10 to 2400; got 0"),
        ({"dpi": 150.5}, "dpi must be a whole number"),
        ({"dpi": True}, "dpi must be a whole number"),
        ({"dpi": 10_000}, "got 10000"),
        ({"style": "poster"}, "style must be one of paper, screen; got 'poster'"),
        ({"titles": "yes"}, "titles must be True or False"),
    ],
)
def test_bad_options_raise_plot_error(kwargs: dict, message: str) -> None:
    with pytest.raises(PlotError, match=message.replace("(", r"\(")):
        FigureOptions(**kwargs)


def test_options_defaults_and_export() -> None:
    opts = px.plots.FigureOptions()
    assert px.plots.FigureOptions is FigureOptions
    assert (opts.format, opts.dpi, opts.style, opts.titles) == ("png", figs.DPI, "paper", False)
    assert not opts.show_titles and FigureOptions(titles=True).show_titles and SCREEN.show_titles
    assert type(FigureOptions(dpi=np.int64(300)).dpi) is int
    with pytest.raises(AttributeError):
        opts.dpi = 10  # type: ignore[misc]  # frozen


# ------------------------------------------------------------------ files
@pytest.mark.parametrize("fmt", FORMATS)
def test_each_format_writes_its_file_type(
    tmp_path: pathlib.Path, impulse_ds: xr.Dataset, fmt: str, few_figures: None
) -> None:
    paths = px.plots.write_figures(
        impulse_ds, tmp_path, impulse_panels=True, options=FigureOptions(format=fmt)
    )
    assert [p.name for p in paths] == [f"fig4_formation_errors.{fmt}", f"fig8_impulse.{fmt}"]
    assert sorted(tmp_path.iterdir()) == sorted(paths)
    for path in paths:
        assert _is_format(path.read_bytes(), fmt), path
        assert not _is_format(path.read_bytes(), "png" if fmt != "png" else "pdf")


def test_compare_figures_honour_the_format(
    tmp_path: pathlib.Path, ds: xr.Dataset, few_figures: None
) -> None:
    results = {"secure": ds, "other": ds.assign(e1=ds.e1 * 2)}
    paths = px.plots.write_compare_figures(results, tmp_path, options=FigureOptions(format="svg"))
    assert [p.name for p in paths] == ["compare_errors.svg", "compare_trajectories.svg"]
    assert all(_is_format(p.read_bytes(), "svg") for p in paths)


@pytest.mark.parametrize("fmt", ["pdf", "svg"])
def test_vector_files_are_reproducible(
    tmp_path: pathlib.Path, ds: xr.Dataset, fmt: str, few_figures: None
) -> None:
    """No creation date, no random ids: the same result writes the same bytes."""
    opts = FigureOptions(format=fmt)
    (first,) = px.plots.write_figures(ds, tmp_path / "a", options=opts)
    (again,) = px.plots.write_figures(ds, tmp_path / "b", options=opts)
    assert first.read_bytes() == again.read_bytes()


@pytest.mark.parametrize("style", ["paper", "screen"])
def test_dpi_sets_the_png_size(
    tmp_path: pathlib.Path, ds: xr.Dataset, style: str, few_figures: None
) -> None:
    sizes = {}
    for dpi in (40, 80):
        opts = FigureOptions(dpi=dpi, style=style)
        (path,) = px.plots.write_figures(ds, tmp_path / str(dpi), options=opts)
        with Image.open(path) as im:
            sizes[dpi] = im.size
    w_in, h_in = (figs.COLUMN_WIDTH, 4.4) if style == "paper" else (7.5, 6.5)
    assert sizes[40] == (round(w_in * 40), round(h_in * 40))
    assert sizes[80] == (round(w_in * 80), round(h_in * 80))


# ------------------------------------------------------------------ styles
def test_paper_style_writes_untitled_serif_figures(
    tmp_path: pathlib.Path, ds: xr.Dataset, few_figures: None
) -> None:
    svg = px.plots.write_figures(ds, tmp_path, options=FigureOptions(format="svg"))[0].read_text()
    assert "Fig. 4" not in svg  # no baked-in "Fig. 4 formation errors — synthetic"
    assert "STIXGeneral" in svg and "DejaVu Sans" not in svg  # serif text, as text (editable)
    titled = FigureOptions(format="svg", titles=True)
    svg = px.plots.write_figures(ds, tmp_path / "t", options=titled)[0].read_text()
    assert "Fig. 4" in svg and "synthetic" in svg


def test_paper_style_never_changes_global_rcparams(
    tmp_path: pathlib.Path, ds: xr.Dataset, few_figures: None
) -> None:
    before = dict(mpl.rcParams)
    px.plots.write_figures(ds, tmp_path, options=PAPER)
    px.plots.write_compare_figures({"a": ds}, tmp_path, options=PAPER)
    px.plots.formation_errors(ds, options=PAPER)
    assert dict(mpl.rcParams) == before
    assert mpl.rcParams["font.family"] != ["serif"]


def test_paper_figure_object(ds: xr.Dataset) -> None:
    fig = px.plots.formation_errors(ds, options=PAPER)
    assert fig.get_suptitle() == ""
    assert fig.get_figwidth() == pytest.approx(figs.COLUMN_WIDTH)
    fig.savefig(io.BytesIO(), format="png")  # outside the style: tick labels stay serif
    for ax in fig.axes:
        assert _families([ax.yaxis.label, ax.title, *ax.get_yticklabels()]) == {"serif"}
        assert ax.get_yticklabels()[0].get_fontsize() == pytest.approx(8.0)
    assert _families(fig.legends[0].get_texts()) == {"serif"}
    wide = px.plots.impulse_attacks(ds, options=PAPER)
    assert wide.get_figwidth() == pytest.approx(figs.PAGE_WIDTH) and wide.get_suptitle() == ""


def test_titles_true_puts_the_title_back(ds: xr.Dataset) -> None:
    fig = px.plots.torques(ds, options=FigureOptions(titles=True))
    assert fig.get_suptitle() == "Fig. 5 control torques — synthetic"
    assert _families([fig.axes[0].yaxis.label]) == {"serif"}


def test_screen_style_is_todays_look(ds: xr.Dataset) -> None:
    for fig in (px.plots.formation_errors(ds), px.plots.formation_errors(ds, options=SCREEN)):
        assert fig.get_suptitle().startswith("Fig. 4 formation errors — synthetic")
        assert fig.get_figwidth() == pytest.approx(7.5)
        assert _families([fig.axes[0].yaxis.label]) == set(mpl.rcParams["font.family"])


def test_options_leave_the_callers_axes_alone(ds: xr.Dataset) -> None:
    axes = Figure().subplots(2, 1)
    fig = px.plots.formation_errors(ds, ax=axes, options=PAPER)
    assert fig.get_suptitle() == "" and fig.get_figwidth() == pytest.approx(6.4)
    assert _families([axes[0].yaxis.label]) == set(mpl.rcParams["font.family"])


def test_compare_figures_paper_and_screen(ds: xr.Dataset) -> None:
    results = {"secure": ds, "dsc-rbfn": ds.assign(e1=ds.e1 * 2), "my-pd": ds}
    paper = cmp.compare_errors(results, options=PAPER)
    assert paper.get_suptitle() == "" and paper.get_figwidth() == pytest.approx(figs.PAGE_WIDTH)
    assert cmp.compare_errors(results).get_suptitle() == "formation errors"
    ax = paper.axes[0]
    assert len({ln.get_linestyle() for ln in ax.lines}) == len(results)  # grayscale-readable
    assert cmp.compare_trajectories(results, options=PAPER).axes[0].get_title() == ""
    assert cmp.compare_trajectories(results).axes[0].get_title() == "trajectories"


# ------------------------------------------------------------------ Fig. 4 and Fig. 8(e, f)
def _style(line) -> tuple[str, str]:
    return (line.get_linestyle(), line.get_marker())


def test_fig4_followers_differ_in_line_style_or_marker(ds: xr.Dataset) -> None:
    for options in (PAPER, SCREEN):
        fig = px.plots.formation_errors(ds, options=options)
        for ax in fig.axes:
            assert len(ax.lines) == N_FOLLOWERS
            styles = [_style(ln) for ln in ax.lines]
            assert all(a != b for a, b in itertools.combinations(styles, 2)), styles
            assert all(marker not in ("", "None") for _, marker in styles)
        handles = fig.legends[0].legend_handles
        assert len({(h.get_linestyle(), h.get_marker()) for h in handles}) == N_FOLLOWERS


def test_fig4_overlay_keeps_followers_apart(ds: xr.Dataset) -> None:
    """On one Axes the line style tells the panels (e1 solid, e2 dashed) and the marker the
    followers."""
    ax = Figure().subplots()
    px.plots.formation_errors(ds, ax=ax)
    e1, e2 = ax.lines[:N_FOLLOWERS], ax.lines[N_FOLLOWERS:]
    assert {ln.get_linestyle() for ln in e1} == {"-"} and {ln.get_linestyle() for ln in e2} == {
        "--"
    }
    assert len({ln.get_marker() for ln in e1}) == N_FOLLOWERS
    assert [ln.get_marker() for ln in e1] == [ln.get_marker() for ln in e2]


def _twin_of(fig: Figure, panel: Axes) -> Axes:
    (twin,) = [
        a for a in fig.axes
        if a is not panel and a.get_position().bounds == panel.get_position().bounds
    ]  # fmt: skip
    return twin


@pytest.mark.parametrize(
    ("panel", "v", "w"), [(4, "a_hat_v", "a_hat_w"), (5, "attack_v", "attack_w")]
)
def test_fig8_m_per_s_and_rad_per_s_on_their_own_axes(
    impulse_ds: xr.Dataset, panel: int, v: str, w: str
) -> None:
    for options in (PAPER, SCREEN):
        fig = px.plots.impulse_attacks(impulse_ds, options=options)
        left = fig.axes[panel]
        right = _twin_of(fig, left)
        assert "[m/s]" in left.get_ylabel() and "rad/s" not in left.get_ylabel()
        assert "[rad/s]" in right.get_ylabel() and "m/s" not in right.get_ylabel()
        assert right.yaxis.get_label_position() == "right"
        followers = [1, 2, 3, 4]
        for line, rid in zip(left.lines[: len(followers)], followers, strict=True):
            np.testing.assert_array_equal(line.get_ydata(), impulse_ds[v].sel(robot=rid).values)
        for line, rid in zip(right.lines, followers, strict=True):
            np.testing.assert_array_equal(line.get_ydata(), impulse_ds[w].sel(robot=rid).values)
            assert line.get_linestyle() == "--"
