"""`phalanx export` (io/_export.py): a result as Foxglove's MCAP and rerun's RRD, each read back
with its own library (mcap's reader, rerun's RrdReader) and checked value by value against the
Dataset: poses, links, time series, times, metadata; NaN left out; the missing extra, bad
input and a failed write."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rerun.chunk import RrdReader
from typer.testing import CliRunner

import phalanx as px
from phalanx.cli._commands import app
from phalanx.io._export import ExportError
from phalanx.io._results import attacked_links

K = 100  # the sample checked in detail: t = 1 s of the 2 s run at 100 samples/s
ROBOT = 3  # a follower of a follower (its leader is robot 1)
INSTALL = 'pip install "phalanx[export]"'


@pytest.fixture(scope="module")
def ds():
    return px.simulate(px.load_scenario("paper-sine", set={"sim.t_final": 2.0}))


@pytest.fixture(scope="module")
def result_nc(ds, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("run") / "result.nc"
    px.save(ds, path)
    return path


@pytest.fixture(scope="module")
def mcap_file(ds, tmp_path_factory) -> Path:
    written = px.export(ds, tmp_path_factory.mktemp("mcap") / "run.mcap")
    assert written.to == "mcap" and written.samples == ds.sizes["time"]
    return written.path


@pytest.fixture(scope="module")
def rrd_file(ds, tmp_path_factory) -> Path:
    written = px.export(ds, tmp_path_factory.mktemp("rrd") / "run.rrd")
    assert written.to == "rrd" and written.samples == ds.sizes["time"]
    return written.path


def expected_ns(ds) -> np.ndarray:
    return np.rint(ds.time.values * 1e9).astype(np.int64)


def at(ds, name: str, k: int, robot: int) -> float:
    return float(ds[name].isel(time=k).sel(robot=robot))


def yaw(theta: float) -> list[float]:
    return [0.0, 0.0, float(np.sin(theta / 2)), float(np.cos(theta / 2))]


def followers(ds) -> list[int]:
    return [int(r) for r, lead in zip(ds.robot.values, ds.leader.values, strict=True) if lead >= 0]


def no_nan(text: str):
    def refuse(constant):
        raise AssertionError(f"{constant} in a JSON message")

    return json.loads(text, parse_constant=refuse)


def read_mcap(path: Path) -> dict[str, list[tuple[int, dict, str, str]]]:
    """topic -> [(log time, message, schema name, schema encoding)], in log time order."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            assert channel.message_encoding == "json"
            assert schema is not None
            out.setdefault(channel.topic, []).append(
                (message.log_time, no_nan(message.data.decode()), schema.name, schema.encoding)
            )
    return out


# --- MCAP ---------------------------------------------------------------------------------


def test_mcap_transforms_are_the_poses(ds, mcap_file):
    topics = read_mcap(mcap_file)
    tf = topics["/tf"]
    assert [t for t, *_ in tf] == expected_ns(ds).tolist()
    assert {(name, enc) for *_, name, enc in tf} == {("foxglove.FrameTransforms", "jsonschema")}
    t, message, *_ = tf[K]
    transforms = {m["child_frame_id"]: m for m in message["transforms"]}
    assert sorted(transforms) == [f"robot_{int(r)}" for r in ds.robot.values]
    mine = transforms[f"robot_{ROBOT}"]
    assert mine["parent_frame_id"] == "world"
    assert mine["timestamp"] == {"sec": 1, "nsec": 0} and t == 1_000_000_000
    x, y, theta = (at(ds, v, K, ROBOT) for v in ("x", "y", "theta"))
    assert mine["translation"] == {"x": x, "y": y, "z": 0.0}
    rotation = mine["rotation"]
    assert [rotation[k] for k in "xyzw"] == pytest.approx(yaw(theta), abs=1e-15)
    assert theta != 0 and rotation["z"] != 0  # a real rotation, not the identity


def test_mcap_links_one_per_follower_from_leader_to_sensor(ds, mcap_file):
    links = read_mcap(mcap_file)["/formation/links"]
    assert len(links) == ds.sizes["time"] and links[0][2] == "foxglove.SceneUpdate"
    for k in (0, K, ds.sizes["time"] - 1):
        (entity,) = links[k][1]["entities"]
        assert entity["frame_id"] == "world" and entity["id"] == "links"
        lines = entity["lines"]
        assert len(lines) == len(followers(ds)) == 4
        for line, robot in zip(lines, followers(ds), strict=True):
            a, b = line["points"]
            leader = int(ds.leader.sel(robot=robot))
            assert (a["x"], a["y"]) == (at(ds, "x", k, leader), at(ds, "y", k, leader))
            # to the follower's sensor point, so the line is the measured distance l, eq. (1)
            length = np.hypot(b["x"] - a["x"], b["y"] - a["y"])
            assert length == pytest.approx(at(ds, "l", k, robot), rel=1e-9)
    robots = read_mcap(mcap_file)["/formation/robots"]
    assert len(robots) == 1
    assert [e["frame_id"] for e in robots[0][1]["entities"]] == [
        f"robot_{int(r)}" for r in ds.robot.values
    ]


def test_mcap_link_colour_follows_the_attack(ds, tmp_path):
    """paper-sine attacks every link throughout: clear robot 4's attack, its link turns grey."""
    clean = ds.copy(deep=True)
    for name in ("attack_theta", "attack_v", "attack_w"):
        clean[name].loc[{"robot": 4}] = 0.0
    hit = attacked_links(clean)
    assert hit[K, list(clean.robot.values).index(3)] and not hit[:, -1].any()
    path = px.export(clean, tmp_path / "clean.mcap").path
    (entity,) = read_mcap(path)["/formation/links"][K][1]["entities"]
    colors = {r: line["color"] for r, line in zip(followers(ds), entity["lines"], strict=True)}
    assert colors[3] == {"r": 1.0, "g": 0.0, "b": 0.0, "a": 1.0}
    assert colors[4]["r"] == colors[4]["g"] == colors[4]["b"] != 1.0


def test_mcap_state_series_equal_the_dataset(ds, mcap_file):
    topics = read_mcap(mcap_file)
    for robot in ds.robot.values:
        assert len(topics[f"/robot_{int(robot)}/state"]) == ds.sizes["time"]
    t, state, schema, _ = topics[f"/robot_{ROBOT}/state"][K]
    assert schema == "phalanx.RobotState" and t == expected_ns(ds)[K]
    assert state["e1"] == at(ds, "e1", K, ROBOT) and state["e1"] != 0
    for name in ("e2", "attack_v", "attack_w", "a_hat_v", "a_hat_w", "received_v", "received_w"):
        assert state[name] == at(ds, name, K, ROBOT), name
    tau = ds.tau.isel(time=K).sel(robot=ROBOT)
    assert state["tau_right"] == float(tau.sel(wheel="right"))
    assert state["tau_left"] == float(tau.sel(wheel="left"))
    assert state["rbf_out_angular"] == float(
        ds.rbf_out.isel(time=K).sel(robot=ROBOT, channel="angular")
    )
    # the root leader's follower-only quantities are NaN: left out, not null
    root = topics["/robot_0/state"][K][1]
    assert "e1" not in root and "a_hat_v" not in root
    assert root["x"] == at(ds, "x", K, 0) and root["v"] == at(ds, "v", K, 0)


def test_mcap_leaves_a_nan_sample_out(ds, tmp_path):
    holed = ds.copy(deep=True)
    holed["e1"].loc[{"robot": ROBOT}] = np.where(np.arange(ds.sizes["time"]) == K, np.nan, 1.0)
    holed["x"].loc[{"robot": 4}] = np.where(np.arange(ds.sizes["time"]) == K, np.nan, 2.0)
    topics = read_mcap(px.export(holed, tmp_path / "holed.mcap").path)  # no NaN: no_nan
    states = topics[f"/robot_{ROBOT}/state"]
    assert "e1" not in states[K][1] and states[K][1]["e2"] == at(ds, "e2", K, ROBOT)
    assert states[K + 1][1]["e1"] == 1.0
    frames = [m["child_frame_id"] for m in topics["/tf"][K][1]["transforms"]]
    assert "robot_4" not in frames and "robot_3" in frames
    (entity,) = topics["/formation/links"][K][1]["entities"]
    assert len(entity["lines"]) == 3  # 2 -> 4 has no end point at this sample


def test_mcap_metadata_and_scenario(ds, mcap_file):
    with open(mcap_file, "rb") as f:
        reader = make_reader(f)
        (meta,) = [m for m in reader.iter_metadata() if m.name == "phalanx"]
        (attachment,) = list(reader.iter_attachments())
    assert meta.metadata["scenario_name"] == "paper-sine"
    assert meta.metadata["phalanx_version"] == px.__version__
    assert meta.metadata["status"] == "ok"
    assert attachment.name == "scenario.toml"
    assert attachment.data.decode() == ds.attrs["scenario"]


# --- RRD ----------------------------------------------------------------------------------


def read_rrd(path: Path) -> dict[str, list]:
    """entity path -> its chunks as pyarrow record batches (static ones too)."""
    out: dict[str, list] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


def timed(batches: list, column: str) -> tuple[np.ndarray, list]:
    """The (time [ns], values) of `column` over the non-static chunks, in time order."""
    times, values = [], []
    for b in batches:
        if "time" in b.schema.names and column in b.schema.names:
            times += b.column("time").cast("int64").to_pylist()
            values += b.column(column).to_pylist()
    order = np.argsort(times, kind="stable")
    return np.asarray(times)[order], [values[k] for k in order]


def static(batches: list, column: str):
    (value,) = [b.column(column).to_pylist()[0] for b in batches if column in b.schema.names]
    return value


def test_rrd_transforms_are_the_poses(ds, rrd_file):
    entities = read_rrd(rrd_file)
    times, translation = timed(entities[f"/world/robot_{ROBOT}"], "Transform3D:translation")
    assert times.tolist() == expected_ns(ds).tolist()
    _, quaternion = timed(entities[f"/world/robot_{ROBOT}"], "Transform3D:quaternion")
    x, y, theta = (ds[v].sel(robot=ROBOT).values for v in ("x", "y", "theta"))
    got = np.array([row[0] for row in translation])
    # rerun stores translations and rotations in float32
    np.testing.assert_allclose(got, np.stack([x, y, 0 * x], -1), rtol=1e-6, atol=1e-6)
    q = np.array([row[0] for row in quaternion])
    np.testing.assert_allclose(q[K], yaw(float(theta[K])), atol=1e-6)
    np.testing.assert_allclose(q[:, 2], np.sin(theta / 2), atol=1e-6)
    labels = static(entities[f"/world/robot_{ROBOT}"], "Arrows3D:labels")
    assert labels == [f"robot {ROBOT}"]


def test_rrd_links_one_per_follower(ds, rrd_file):
    times, strips = timed(read_rrd(rrd_file)["/world/links"], "LineStrips3D:strips")
    assert times.tolist() == expected_ns(ds).tolist()
    assert all(len(row) == len(followers(ds)) == 4 for row in strips)
    for (a, b), robot in zip(strips[K], followers(ds), strict=True):
        leader = int(ds.leader.sel(robot=robot))
        assert a[:2] == pytest.approx([at(ds, "x", K, leader), at(ds, "y", K, leader)], abs=1e-5)
        length = np.hypot(b[0] - a[0], b[1] - a[1])
        assert length == pytest.approx(at(ds, "l", K, robot), rel=1e-5)
    _, colors = timed(read_rrd(rrd_file)["/world/links"], "LineStrips3D:colors")
    assert set(colors[K]) == {0xFF0000FF}  # every link of paper-sine is attacked: red


def test_rrd_scalars_equal_the_dataset(ds, rrd_file):
    entities = read_rrd(rrd_file)
    for name in ("e1", "e2", "attack_v", "attack_w", "a_hat_v", "a_hat_w", "received_v"):
        times, values = timed(entities[f"/robot_{ROBOT}/{name}"], "Scalars:scalars")
        assert times.tolist() == expected_ns(ds).tolist(), name
        got = np.array([row[0] for row in values])
        np.testing.assert_array_equal(got, ds[name].sel(robot=ROBOT).values, err_msg=name)
    _, tau = timed(entities[f"/robot_{ROBOT}/tau_left"], "Scalars:scalars")
    assert tau[K][0] == float(ds.tau.isel(time=K).sel(robot=ROBOT, wheel="left"))
    names = static(entities[f"/robot_{ROBOT}/e1"], "SeriesLines:names")
    assert names == ["e1 [m]"]
    assert "/robot_0/e1" not in entities and "/robot_0/x" in entities  # NaN throughout: left out


def test_rrd_metadata_and_scenario(ds, rrd_file):
    entities = read_rrd(rrd_file)
    props = entities["/__properties/phalanx"]
    assert static(props, "scenario_name") == ["paper-sine"]
    assert static(props, "phalanx_version") == [px.__version__]
    assert static(entities["/scenario"], "TextDocument:text") == [ds.attrs["scenario"]]


def test_rrd_leaves_a_nan_sample_out(ds, tmp_path):
    holed = ds.copy(deep=True)
    holed["e1"].loc[{"robot": ROBOT}] = np.where(np.arange(ds.sizes["time"]) == K, np.nan, 1.0)
    entities = read_rrd(px.export(holed, tmp_path / "holed.rrd").path)
    times, values = timed(entities[f"/robot_{ROBOT}/e1"], "Scalars:scalars")
    assert len(times) == ds.sizes["time"] - 1 and expected_ns(ds)[K] not in times
    assert {row[0] for row in values} == {1.0}


# --- the function, the command, what goes wrong -------------------------------------------


def test_format_and_file_name_from_the_path(result_nc, tmp_path):
    written = px.export(result_nc, to="rrd")
    assert written.path == result_nc.with_suffix(".rrd") and written.path.is_file()
    assert px.export(result_nc, tmp_path / "a.MCAP").to == "mcap"
    with pytest.raises(ExportError, match=r"mcap .* or rrd"):
        px.export(result_nc, tmp_path / "a.bin")
    with pytest.raises(ExportError, match="unknown export format 'zip'"):
        px.export(result_nc, tmp_path / "a.bin", to="zip")
    with pytest.raises(ExportError, match="give the file"):
        px.export(px.open_result(result_nc), to="mcap")
    assert issubclass(ExportError, px.PhalanxError) and ExportError.exit_code == 2


def test_a_failed_write_leaves_the_earlier_file(ds, tmp_path, monkeypatch):
    import phalanx.io._export as export

    path = tmp_path / "run.mcap"
    path.write_bytes(b"earlier")
    calls = []

    def fail_later(message):
        calls.append(1)
        if len(calls) > 50:
            raise OSError(28, "No space left on device")
        return b"{}"

    monkeypatch.setattr(export, "_dumps", fail_later)
    with pytest.raises(px.PhalanxError, match="no space left"):
        px.export(ds, path)
    assert path.read_bytes() == b"earlier"
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap"]  # no partial file left


def one_error_line(result, *fragments: str) -> str:
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert "Traceback" not in result.output
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    return lines[0]


def test_command_writes_beside_the_result(ds, result_nc):
    runner = CliRunner()
    out = runner.invoke(app, ["export", str(result_nc), "--to", "mcap", "-q"])
    assert out.exit_code == 0, out.output
    path = result_nc.with_suffix(".mcap")
    n_t = ds.sizes["time"]
    n_messages = n_t * (2 + ds.sizes["robot"]) + 1  # /tf, links, a state per robot; markers
    assert out.stdout.strip() == f"wrote {path} ({n_messages} messages, {n_t} samples)"
    assert len(read_mcap(path)["/tf"]) == n_t
    rrd = result_nc.parent / "other" / "x.rrd"
    out = runner.invoke(app, ["export", str(result_nc), "-o", str(rrd), "-q"])
    assert out.exit_code == 0, out.output
    assert out.stdout.startswith(f"wrote {rrd} (") and f", {n_t} samples)" in out.stdout
    assert len(timed(read_rrd(rrd)["/robot_3/e1"], "Scalars:scalars")[0]) == n_t


def test_command_refuses_bad_input_in_one_line(result_nc, tmp_path):
    runner = CliRunner()
    one_error_line(
        runner.invoke(app, ["export", str(result_nc), "--to", "nosuch"]), "'nosuch'", "mcap"
    )
    text = tmp_path / "notes.nc"
    text.write_text("not a result\n")
    one_error_line(runner.invoke(app, ["export", str(text), "--to", "mcap"]), "not a phalanx")
    one_error_line(
        runner.invoke(app, ["export", str(tmp_path / "missing.nc"), "--to", "rrd"]),
        "no such result file",
    )
    one_error_line(runner.invoke(app, ["export", str(result_nc)]), "mcap", "rrd")
    assert not text.with_suffix(".mcap").exists()


@pytest.mark.parametrize(
    ("to", "modules", "package"),
    [("mcap", ("mcap", "mcap.writer"), "mcap"), ("rrd", ("rerun",), "rerun-sdk")],
)
def test_a_missing_extra_says_what_to_install(
    result_nc, tmp_path, monkeypatch, to, modules, package
):
    for name in modules:
        monkeypatch.setitem(sys.modules, name, None)  # `import name` raises ImportError
    with pytest.raises(ExportError) as caught:
        px.export(result_nc, tmp_path / f"x.{to}")
    assert package in str(caught.value) and INSTALL in str(caught.value)
    out = CliRunner().invoke(app, ["export", str(result_nc), "--to", to, "-o", str(tmp_path / "y")])
    one_error_line(out, package, INSTALL)
    assert list(tmp_path.iterdir()) == []


def test_the_guide_s_code_runs_as_written(result_nc, tmp_path, monkeypatch):
    """docs/export.md's Python blocks, in order, in one namespace, on a run in
    runs/paper-sine/ (a short one here)."""
    import re
    import shutil

    text = (Path(__file__).resolve().parents[2] / "docs" / "export.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 2
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs" / "paper-sine").mkdir(parents=True)
    shutil.copy(result_nc, tmp_path / "runs" / "paper-sine" / "result.nc")
    namespace: dict = {"__name__": "__docs__"}
    for k, block in enumerate(blocks):
        exec(compile(block, f"docs/export.md block {k + 1}", "exec"), namespace)
    for name in ("runs/paper-sine/result.mcap", "runs/paper-sine/result.rrd", "run.rrd"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert namespace["batch"].num_rows > 0  # robot 3's e1, read back
