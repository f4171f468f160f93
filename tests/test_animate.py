"""`phalanx animate`: frames, formats, errors (on a tiny synthetic result, no simulation)."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from PIL import Image
from typer.testing import CliRunner

from phalanx.cli._commands import app
from phalanx.io import _animate as anim
from phalanx.io._results import save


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
    flags = anim.attacked(synthetic_result())
    assert not flags[:, 0].any()
    assert flags[:, 1].sum() == 21  # t = 1.0, 1.1, ..., 3.0


@pytest.mark.parametrize(("every", "frames"), [pytest.param(1, 31, marks=pytest.mark.slow), (4, 8)])
def test_gif_has_the_expected_number_of_frames(tmp_path, every, frames):
    path, n = anim.write_animation(synthetic_result(), tmp_path / "f.gif", fps=10, every=every)
    assert n == frames == len(anim.frame_indices(31, every))
    with Image.open(path) as im:
        assert im.n_frames == frames


def test_cli_animate(tmp_path, monkeypatch):
    res = save(synthetic_result(), tmp_path / "result.nc")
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
