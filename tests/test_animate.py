"""`phalanx animate`: frames, formats, errors, the fixed frame, labels, progress and the
draw-once background (on tiny synthetic results, no simulation)."""

from __future__ import annotations

import stat
from pathlib import Path

import matplotlib as mpl
import numpy as np
import pytest
import xarray as xr
from matplotlib.backends.backend_agg import FigureCanvasAgg
from PIL import Image
from typer.testing import CliRunner

from phalanx import AnimationError
from phalanx.cli._commands import app
from phalanx.io import _animate as anim
from phalanx.io._results import attacked_links, save


def synthetic_result(n: int = 31) -> xr.Dataset:
    """Robot 0 drives straight, robot 1 follows 3 m behind; the link is attacked for t >= 1 s."""
    t = np.linspace(0.0, 3.0, n)
    x = np.stack([0.5 * t, 0.5 * t - 3.0], -1)
    y = np.zeros_like(x)
    th = np.zeros_like(x)
    att = np.zeros_like(x)
    att[t >= 1.0, 1] = 0.5
    nan = np.full_like(x, np.nan)
    nan[:, 1] = 0.0
    dims = ("time", "robot")
    return xr.Dataset(
        {
            "x": (dims, x),
            "y": (dims, y),
            "theta": (dims, th),
            "attack_v": (dims, np.where(np.isnan(nan), np.nan, att)),
            "attack_w": (dims, nan),
            "attack_theta": (dims, nan),
            "leader": (("robot",), np.array([-1, 0])),
            "sensor_offset": (("robot",), np.array([np.nan, 0.3])),
        },
        coords={"time": t, "robot": [0, 1]},
        attrs={"scenario_name": "synthetic"},
    )


def test_attacked_flags_follow_the_attack():
    flags = attacked_links(synthetic_result())
    assert not flags[:, 0].any()
    assert flags[:, 1].sum() == 21  # t = 1.0, 1.1, ..., 3.0


def test_a_denial_of_service_window_marks_the_link_attacked_without_false_data():
    ds = synthetic_result()
    ds["attack_v"] = ds.attack_v * 0.0
    dos = np.zeros(ds.attack_v.shape)
    dos[5:8, 1] = 1.0
    ds["dos"] = (ds.attack_v.dims, dos)
    flags = attacked_links(ds)
    assert flags[:, 1].sum() == 3 and not flags[:, 0].any()


@pytest.mark.parametrize(("every", "frames"), [pytest.param(1, 31, marks=pytest.mark.slow), (4, 8)])
def test_gif_has_the_expected_number_of_frames(tmp_path, every, frames):
    path, n = anim.write_animation(synthetic_result(), tmp_path / "f.gif", fps=10, every=every)
    assert n == frames == len(anim.frame_indices(31, every))
    with Image.open(path) as im:
        assert im.n_frames == frames


def as_stored_result(ds: xr.Dataset) -> xr.Dataset:
    """`ds` with every variable a result file must hold (NaN where the test has none) and
    phalanx's provenance: what `phalanx animate` accepts as a result (io/_check.py)."""
    from phalanx.io._variables import VARIABLES

    out = ds.assign_coords(wheel=["right", "left"], channel=["linear", "angular"])
    for var in VARIABLES:
        if var.name not in out:
            dims = ("time", *var.dims)
            shape = tuple(out.sizes[d] for d in dims)
            out[var.name] = (dims, np.full(shape, np.nan))
    return out.assign_attrs(phalanx_version="test")


def test_cli_animate(tmp_path, monkeypatch):
    res = save(as_stored_result(synthetic_result()), tmp_path / "result.nc")
    out = tmp_path / "formation.gif"
    runner = CliRunner()
    r = runner.invoke(app, ["animate", str(res), "--out", str(out), "--every", "3", "--fps", "5"])
    assert r.exit_code == 0, r.output
    assert "11 frames" in r.output
    with Image.open(out) as im:
        assert im.n_frames == 11
    r = runner.invoke(app, ["animate", str(res), "--out", str(tmp_path / "f.avi")])
    assert r.exit_code == 2 and "unknown animation format" in r.stderr
    monkeypatch.setattr(anim.animation.writers, "is_available", lambda name: False)
    r = runner.invoke(app, ["animate", str(res), "--out", str(tmp_path / "f.mp4")])
    assert r.exit_code == 2 and "ffmpeg" in r.stderr


def wandering_result(n: int = 41, failed: bool = False) -> xr.Dataset:
    """Three robots on a spiral (robot 2 swings far out to the left and down), so the frame
    must follow more than the start poses; `failed`: NaN after 70 % of the run."""
    t = np.linspace(0.0, 8.0, n)
    r = np.array([1.0, 2.0, 6.0])
    x = r * np.cos(0.6 * t[:, None] + np.array([0, 0.5, 1.0])) + 0.4 * t[:, None]
    y = r * np.sin(0.6 * t[:, None] + np.array([0, 0.5, 1.0]))
    th = np.arctan2(np.gradient(y, axis=0), np.gradient(x, axis=0))
    if failed:
        x[int(0.7 * n) :] = y[int(0.7 * n) :] = th[int(0.7 * n) :] = np.nan
    dims = ("time", "robot")
    zeros = np.zeros_like(x)
    return xr.Dataset(
        {"x": (dims, x), "y": (dims, y), "theta": (dims, th), "attack_v": (dims, zeros),
         "leader": (("robot",), np.array([-1, 0, 1])),
         "sensor_offset": (("robot",), np.array([np.nan, 0.3, 0.3]))},
        coords={"time": t, "robot": [0, 1, 2]},
        attrs={"scenario_name": "wandering"},
    )  # fmt: skip


@pytest.mark.parametrize("failed", [False, True])
def test_frame_holds_every_robot_at_every_frame(failed: bool) -> None:
    ds = wandering_result(failed=failed)
    scene = anim.Scene(ds, anim.poses(ds), trail=2.0, dpi=40, labels=True)
    (x0, x1), (y0, y1) = scene.ax.get_xlim(), scene.ax.get_ylim()
    assert (x0, x1, y0, y1) == pytest.approx(scene.limits)
    for i in anim.frame_indices(ds.sizes["time"], 2):
        scene.draw(int(i))
        assert scene.ax.get_xlim() == (x0, x1) and scene.ax.get_ylim() == (y0, y1)  # fixed
        for body in scene.bodies:
            if body.get_visible():
                bx, by = body.get_xy().T
                assert (x0 < bx).all() and (bx < x1).all() and (y0 < by).all() and (by < y1).all()
    x, y = ds.x.values, ds.y.values
    fin = np.isfinite(x)
    assert x0 < x[fin].min() and x[fin].max() < x1 and y0 < y[fin].min() and y[fin].max() < y1
    assert y[fin].min() < y[0].min() - 4  # robot 2 swings far from where the robots start


def test_frame_limits_without_a_finite_pose_raise() -> None:
    ds = wandering_result()
    ds["x"] = ds.x * np.nan
    with pytest.raises(AnimationError, match="no finite robot position"):
        anim.write_animation(ds, "never.gif")


def test_robots_are_labelled_with_their_ids() -> None:
    ds = wandering_result(failed=True)
    scene = anim.Scene(ds, anim.poses(ds), trail=2.0, dpi=40, labels=True)
    i = 10
    scene.draw(i)
    assert [label.get_marker() for label in scene.labels] == ["$0$", "$1$", "$2$"]
    for k, label in enumerate(scene.labels):
        assert label.get_visible()
        assert label.get_xydata().tolist() == [[ds.x.values[i, k], ds.y.values[i, k]]]
    scene.draw(ds.sizes["time"] - 1)  # after the failure: no pose, no body, no label
    assert not any(t.get_visible() for t in scene.labels)
    assert not any(b.get_visible() for b in scene.bodies)
    assert anim.Scene(ds, anim.poses(ds), 2.0, 40, labels=False).labels == []


def test_labels_change_the_pixels(tmp_path: Path) -> None:
    ds = wandering_result()
    with_ids = anim.Scene(ds, anim.poses(ds), 2.0, 60, labels=True).draw(5)
    without = anim.Scene(ds, anim.poses(ds), 2.0, 60, labels=False).draw(5)
    assert with_ids.shape == without.shape and (with_ids != without).any(axis=-1).sum() > 20


def test_progress_callback_gets_the_fraction_of_frames(tmp_path: Path) -> None:
    seen: list[float] = []
    _, n = anim.write_animation(
        wandering_result(), tmp_path / "p.gif", every=4, progress=seen.append
    )
    assert n == 11 and len(seen) == n + 1
    assert seen[0] == 0.0 and seen[-1] == pytest.approx(1.0)
    assert seen == sorted(seen)


def test_progress_bar_on_stderr(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    anim.write_animation(wandering_result(), tmp_path / "p.gif", every=8, progress=True)
    captured = capsys.readouterr()
    assert "animate p.gif" in captured.err and captured.out == ""


def test_background_is_drawn_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Frames redraw only the moving artists: the whole figure is drawn once, whatever the
    number of frames."""
    calls = []
    draw = FigureCanvasAgg.draw
    monkeypatch.setattr(FigureCanvasAgg, "draw", lambda self: calls.append(1) or draw(self))
    path, n = anim.write_animation(wandering_result(), tmp_path / "b.gif", every=2)
    assert n == 21 and len(calls) == 1
    with Image.open(path) as im:
        assert im.n_frames == n
        im.seek(0)
        first = np.asarray(im.convert("RGB"))
        im.seek(n - 1)
        last = np.asarray(im.convert("RGB"))
    assert (first != last).any(axis=-1).sum() > 100  # the robots moved


def _fake_ffmpeg(tmp_path: Path, body: str) -> Path:
    script = tmp_path / "ffmpeg"
    script.write_text("#!/bin/sh\n" + body)
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    return script


def test_mp4_pipes_raw_frames_to_ffmpeg(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A stand-in ffmpeg that stores what it is piped: every frame, as rgb24 of the frame size."""
    fake = _fake_ffmpeg(tmp_path, 'for last; do :; done\ncat > "$last"\n')
    monkeypatch.setitem(mpl.rcParams, "animation.ffmpeg_path", str(fake))
    monkeypatch.setattr(anim.animation.writers, "is_available", lambda name: True)
    ds = wandering_result()
    path, n = anim.write_animation(ds, tmp_path / "f.mp4", every=5, dpi=40)
    h, w, _ = anim.Scene(ds, anim.poses(ds), 10.0, 40, labels=True).draw(0).shape
    assert n == 9 and path.stat().st_size == n * h * w * 3


def test_mp4_ffmpeg_failure_is_an_animation_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fake = _fake_ffmpeg(tmp_path, 'cat > /dev/null\necho "Unknown encoder libx264" >&2\nexit 1\n')
    monkeypatch.setitem(mpl.rcParams, "animation.ffmpeg_path", str(fake))
    monkeypatch.setattr(anim.animation.writers, "is_available", lambda name: True)
    with pytest.raises(AnimationError, match=r"ffmpeg failed.*Unknown encoder libx264"):
        anim.write_animation(wandering_result(), tmp_path / "f.mp4", every=5, dpi=40)
