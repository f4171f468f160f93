"""A result for the robotics viewers (`phalanx export`): Foxglove's MCAP and rerun's RRD.

Reads a result Dataset, never simulates. Both files carry the same content, named the same way
(docs/export.md):

- every robot's pose as a transform from the frame "world" to "robot_<id>": translation
  (x, y, 0), rotation the quaternion (0, 0, sin(theta/2), cos(theta/2)) of its heading (theta
  counter-clockwise from the world's x axis, the robot's x axis forward);
- the formation links, one line per follower from its leader's axle centre to its own sensor
  point (d_j ahead of its axle, eq. 1: the line is l long), red while attacked
  (`attacked_links`), grey otherwise;
- every (time, robot) variable of the result as a time series per robot, a (time, robot,
  wheel | channel) one as one series per label (`tau_right`, `tau_left`, `rbf_out_linear`,
  ...). A NaN sample is left out (JSON has no NaN; a series of the root leader that is NaN
  throughout, e1 for example, is not written at all);
- the result's attributes (scenario name, phalanx version, ...) as metadata, and the resolved
  scenario (TOML).

Times are the result's sample times, in integer nanoseconds from the start of the run.

MCAP (package `mcap`): JSON messages with JSON-schema schemas under Foxglove's schema names,
which Foxglove's 3D and Plot panels read: `/tf` (foxglove.FrameTransforms, one per sample),
`/formation/links` (foxglove.SceneUpdate, one per sample), `/formation/robots` (one
SceneUpdate at the first sample: an arrow and a label per robot, locked to its frame),
`/robot_<id>/state` (phalanx.RobotState, one per robot and sample), a metadata record
"phalanx" and the attachment "scenario.toml".

RRD (package `rerun-sdk`): a recording of its own (not rerun's global one) on the duration
timeline "time": `world/robot_<id>` (Transform3D, and a static arrow), `world/links`
(LineStrips3D), `robot_<id>/<series>` (Scalars), `scenario` (a static TextDocument), the
attributes as the recording property "phalanx". Sent column by column (`send_columns`).

Both packages are the `export` extra (`pip install "phalanx[export]"`); without the one a
format needs, an ExportError says so. The file is written atomically (io/_atomic.py).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import xarray as xr

from .._errors import ExportError
from .._progress import Progress, run_bar
from ._atomic import OutputError, atomic_file, atomic_path, reason
from ._results import attacked_links, open_result

FORMATS = {"mcap": "Foxglove MCAP", "rrd": "rerun RRD"}
SUFFIXES = {"mcap": ".mcap", "rrd": ".rrd"}
INSTALL = 'pip install "phalanx[export]"'
WORLD = "world"
BODY = 0.03  # a robot's arrow, of the larger extent of the run (as the animation's triangle)
LINK_RGBA = {True: (1.0, 0.0, 0.0, 1.0), False: (0.5, 0.5, 0.5, 1.0)}  # attacked, not
LINK_PIXELS = 2.0  # link thickness on screen [px] (Foxglove: scale-invariant lines)
PROGRESS_STEPS = 100  # progress callbacks per export


class Export(NamedTuple):
    """What `export_result` wrote: the file, its format, the result's samples and the
    messages (MCAP) or rows (RRD: every `send_columns` row and static log) it holds."""

    path: Path
    to: str
    samples: int
    messages: int


def robot_frame(robot: int) -> str:
    """The frame (MCAP) and entity name (RRD) of a robot: "robot_<id>"."""
    return f"robot_{robot}"


def yaw_quaternion(theta: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w) of rotations by `theta` about the z axis."""
    half = 0.5 * np.asarray(theta, dtype=float)
    zero = np.zeros_like(half)
    return np.stack([zero, zero, np.sin(half), np.cos(half)], axis=-1)


def time_ns(ds: xr.Dataset) -> np.ndarray:
    """The sample times as int64 nanoseconds from the start of the run (time[0] is 0 for a
    run; a time before it is clipped to 0: MCAP's times are unsigned)."""
    t = np.asarray(ds["time"].values, dtype=float)
    return np.maximum(np.rint(t * 1e9), 0).astype(np.int64)


class Series(NamedTuple):
    """One time series of one robot: its name, unit, meaning and (time,) values."""

    name: str
    units: str
    long_name: str
    values: np.ndarray


def robot_series(ds: xr.Dataset) -> dict[int, list[Series]]:
    """Every (time, robot[, wheel | channel]) variable of `ds` as series per robot id, in the
    Dataset's order; a series with no finite sample (a follower-only quantity of the root
    leader) is left out."""
    robots = [int(r) for r in ds["robot"].values]
    out: dict[int, list[Series]] = {r: [] for r in robots}
    for name, da in ds.data_vars.items():
        if da.dims[:2] != ("time", "robot") or da.ndim > 3 or da.dtype.kind not in "fiub":
            continue
        units = str(da.attrs.get("units", ""))
        long_name = str(da.attrs.get("long_name", name))
        values = np.asarray(da.values, dtype=float)
        if da.ndim == 2:
            columns = [(str(name), values)]
        else:
            labels = [str(v) for v in da[da.dims[2]].values]
            columns = [(f"{name}_{lab}", values[..., k]) for k, lab in enumerate(labels)]
        for field, vals in columns:
            for k, r in enumerate(robots):
                v = vals[:, k]
                if np.isfinite(v).any():
                    out[r].append(Series(field, units, long_name, v))
    return out


class Geometry(NamedTuple):
    """What both formats draw, as (time, robot) arrays and the links."""

    robots: list[int]
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    links: list[tuple[int, int]]  # (leader column, follower column)
    start: np.ndarray  # (time, link, 2): the leader's axle centre
    end: np.ndarray  # (time, link, 2): the follower's sensor point
    hit: np.ndarray  # (time, link) bool: the link is attacked
    arrow: float  # a robot's arrow length [m]


def geometry(ds: xr.Dataset) -> Geometry:
    robots = [int(r) for r in ds["robot"].values]
    x, y, th = (
        np.asarray(ds[v].transpose("time", "robot").values, float) for v in "x y theta".split()
    )
    leader = [int(v) for v in ds["leader"].values]
    col = {r: k for k, r in enumerate(robots)}
    links = [(col[leader[k]], k) for k in range(len(robots)) if leader[k] >= 0]
    d = np.nan_to_num(np.asarray(ds["sensor_offset"].values, float))
    sx, sy = x + d * np.cos(th), y + d * np.sin(th)
    lead = [i for i, _ in links]
    fol = [j for _, j in links]
    start = np.stack([x[:, lead], y[:, lead]], axis=-1)
    end = np.stack([sx[:, fol], sy[:, fol]], axis=-1)
    hit = attacked_links(ds)[:, fol]
    xs, ys = np.concatenate([x.ravel(), sx.ravel()]), np.concatenate([y.ravel(), sy.ravel()])
    fin = np.isfinite(xs) & np.isfinite(ys)
    extent = max(np.ptp(xs[fin]), np.ptp(ys[fin]), 1.0) if fin.any() else 1.0
    return Geometry(robots, x, y, th, links, start, end, hit, BODY * float(extent))


def attributes(ds: xr.Dataset) -> dict[str, str]:
    """The result's attributes as strings, the scenario's TOML left out (written apart)."""
    return {str(k): str(v) for k, v in ds.attrs.items() if k != "scenario"}


# --- MCAP ---------------------------------------------------------------------------------


def _mcap_writer():
    try:
        from mcap.writer import Writer
    except ImportError:
        raise ExportError(
            f"export to MCAP needs the mcap package, which is not installed: {INSTALL}"
        ) from None
    return Writer


def _number(description: str) -> dict[str, Any]:
    return {"type": "number", "description": description}


def _object(properties: dict[str, Any], title: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": properties}
    if title:
        out["title"] = title
    return out


def _xyz(title: str) -> dict[str, Any]:
    return _object({k: _number(f"{k} component") for k in "xyz"}, title)


def _time_schema(title: str) -> dict[str, Any]:
    return _object(
        {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
        },
        title,
    )


_QUATERNION = _object({k: _number(f"{k} value") for k in "xyzw"}, "foxglove.Quaternion")
_COLOR = _object({k: _number(f"{k} (0-1)") for k in "rgba"}, "foxglove.Color")
_POSE = _object({"position": _xyz("foxglove.Vector3"), "orientation": _QUATERNION}, "foxglove.Pose")


def _frame_transform_schema() -> dict[str, Any]:
    return _object(
        {
            "timestamp": _time_schema("time"),
            "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"},
            "translation": _xyz("foxglove.Vector3"),
            "rotation": _QUATERNION,
        },
        "foxglove.FrameTransform",
    )


def _frame_transforms_schema() -> dict[str, Any]:
    return _object(
        {"transforms": {"type": "array", "items": _frame_transform_schema()}},
        "foxglove.FrameTransforms",
    )


def _scene_update_schema() -> dict[str, Any]:
    array = {"type": "array", "items": {"type": "object"}}
    line = _object(
        {
            "type": {"type": "integer", "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST"},
            "pose": _POSE,
            "thickness": _number("line thickness"),
            "scale_invariant": {"type": "boolean"},
            "points": {"type": "array", "items": _xyz("foxglove.Point3")},
            "color": _COLOR,
            "colors": {"type": "array", "items": _COLOR},
            "indices": {"type": "array", "items": {"type": "integer", "minimum": 0}},
        },
        "foxglove.LinePrimitive",
    )
    entity = _object(
        {
            "timestamp": _time_schema("time"),
            "frame_id": {"type": "string"},
            "id": {"type": "string"},
            "lifetime": _time_schema("duration"),
            "frame_locked": {"type": "boolean"},
            "metadata": array,
            "arrows": array,
            "cubes": array,
            "spheres": array,
            "cylinders": array,
            "lines": {"type": "array", "items": line},
            "triangles": array,
            "texts": array,
            "models": array,
        },
        "foxglove.SceneEntity",
    )
    return _object(
        {"deletions": array, "entities": {"type": "array", "items": entity}},
        "foxglove.SceneUpdate",
    )


def _state_schema(series: dict[int, list[Series]]) -> dict[str, Any]:
    fields: dict[str, dict[str, Any]] = {}
    for per_robot in series.values():
        for s in per_robot:
            fields.setdefault(s.name, _number(f"{s.long_name} [{s.units}]"))
    return {
        **_object({"timestamp": _time_schema("time"), **fields}, "phalanx.RobotState"),
        "description": "One robot's recorded quantities at one sample (docs/results.md); a "
        "quantity without a value there is left out",
    }


def _stamp(ns: int) -> dict[str, int]:
    sec, nsec = divmod(ns, 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


_JSON = json.JSONEncoder(separators=(",", ":"), allow_nan=False)  # no NaN reaches a message


def _dumps(message: dict[str, Any]) -> bytes:
    return _JSON.encode(message).encode()


_IDENTITY = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
             "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}  # fmt: skip


def _entity(stamp: dict[str, int], frame: str, ident: str, **primitives: Any) -> dict[str, Any]:
    entity: dict[str, Any] = {
        "timestamp": stamp,
        "frame_id": frame,
        "id": ident,
        "lifetime": {"sec": 0, "nsec": 0},  # until replaced
        "frame_locked": frame != WORLD,
        "metadata": [],
    }
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts"):
        entity[kind] = primitives.get(kind, [])
    entity["models"] = []
    return entity


def _rgba(rgba: tuple[float, float, float, float]) -> dict[str, float]:
    return dict(zip("rgba", rgba, strict=True))


def _robot_markers(g: Geometry, stamp: dict[str, int]) -> dict[str, Any]:
    """A SceneUpdate with an arrow along each robot's x axis and its label, locked to its
    frame (sent once: they move with the frames)."""
    entities = []
    for k, r in enumerate(g.robots):
        color = _rgba(_palette(k))
        arrow = {
            "pose": _IDENTITY,
            "shaft_length": 0.7 * g.arrow,
            "shaft_diameter": 0.15 * g.arrow,
            "head_length": 0.3 * g.arrow,
            "head_diameter": 0.4 * g.arrow,
            "color": color,
        }
        text = {
            "pose": {**_IDENTITY, "position": {"x": 0.0, "y": 0.0, "z": 0.5 * g.arrow}},
            "billboard": True,
            "font_size": 14.0,
            "scale_invariant": True,
            "color": color,
            "text": f"robot {r}",
        }
        entities.append(
            _entity(stamp, robot_frame(r), robot_frame(r), arrows=[arrow], texts=[text])
        )
    return {"deletions": [], "entities": entities}


def _palette(k: int) -> tuple[float, float, float, float]:
    """matplotlib's tab10 colour k (the robots' colours in the figures), without matplotlib."""
    tab10 = ("1f77b4", "ff7f0e", "2ca02c", "d62728", "9467bd",
             "8c564b", "e377c2", "7f7f7f", "bcbd22", "17becf")  # fmt: skip
    h = tab10[k % len(tab10)]
    r, g, b = (int(h[i : i + 2], 16) / 255 for i in (0, 2, 4))
    return (r, g, b, 1.0)


class _StateRows(NamedTuple):
    """One robot's series as Python lists, row by sample (json encodes those fastest)."""

    topic: str
    names: list[str]
    values: list[list[float]]
    finite: list[list[bool]]
    all_finite: list[bool]

    @classmethod
    def of(cls, robot: int, series: list[Series], n_t: int) -> _StateRows:
        values = np.stack([s.values for s in series], -1) if series else np.zeros((n_t, 0))
        finite = np.isfinite(values)
        return cls(
            f"/{robot_frame(robot)}/state",
            [s.name for s in series],
            values.tolist(),
            finite.tolist(),
            np.all(finite, axis=1).tolist(),
        )


def _mcap_messages(
    g: Geometry, series: dict[int, list[Series]], ns: np.ndarray
) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log time, message) of every message, in time order."""
    frames = [robot_frame(r) for r in g.robots]
    xs, ys, quats = g.x.tolist(), g.y.tolist(), yaw_quaternion(g.theta).tolist()
    pose_ok = (np.isfinite(g.x) & np.isfinite(g.y) & np.isfinite(g.theta)).tolist()
    start, end, hit = g.start.tolist(), g.end.tolist(), g.hit.tolist()
    link_ok = (np.isfinite(g.start).all(-1) & np.isfinite(g.end).all(-1)).tolist()
    colors = {flag: _rgba(c) for flag, c in LINK_RGBA.items()}
    states = [_StateRows.of(r, per_robot, len(ns)) for r, per_robot in series.items()]
    for i, t in enumerate(ns.tolist()):
        stamp = _stamp(t)
        if i == 0:
            yield "/formation/robots", t, _robot_markers(g, stamp)
        transforms = [
            {
                "timestamp": stamp,
                "parent_frame_id": WORLD,
                "child_frame_id": frames[k],
                "translation": {"x": xs[i][k], "y": ys[i][k], "z": 0.0},
                "rotation": dict(zip("xyzw", quats[i][k], strict=True)),
            }
            for k in range(len(frames))
            if pose_ok[i][k]
        ]
        yield "/tf", t, {"transforms": transforms}
        lines = [
            {
                "type": 0,  # LINE_STRIP: from the leader to the follower's sensor point
                "pose": _IDENTITY,
                "thickness": LINK_PIXELS,
                "scale_invariant": True,
                "points": [{"x": a[0], "y": a[1], "z": 0.0}, {"x": b[0], "y": b[1], "z": 0.0}],
                "color": colors[h],
                "colors": [],
                "indices": [],
            }
            for a, b, h, ok in zip(start[i], end[i], hit[i], link_ok[i], strict=True)
            if ok
        ]
        yield (
            "/formation/links",
            t,
            {"deletions": [], "entities": [_entity(stamp, WORLD, "links", lines=lines)]},
        )
        for rows in states:
            state: dict[str, Any] = {"timestamp": stamp}
            if rows.all_finite[i]:
                state.update(zip(rows.names, rows.values[i], strict=True))
            else:
                fields = zip(rows.names, rows.values[i], rows.finite[i], strict=True)
                state.update((n, v) for n, v, f in fields if f)
            yield rows.topic, t, state


def _write_mcap(ds: xr.Dataset, path: Path, on_progress: Callable[[float], None]) -> int:
    Writer = _mcap_writer()
    from .. import __version__

    g, series, ns = geometry(ds), robot_series(ds), time_ns(ds)
    schemas = {
        "/tf": ("foxglove.FrameTransforms", _frame_transforms_schema()),
        "/formation/links": ("foxglove.SceneUpdate", _scene_update_schema()),
        "/formation/robots": ("foxglove.SceneUpdate", _scene_update_schema()),
    }
    state = ("phalanx.RobotState", _state_schema(series))
    schemas.update({f"/{robot_frame(r)}/state": state for r in series})
    n_t = len(ns)
    every = max(1, n_t // PROGRESS_STEPS)
    count = 0
    with atomic_file(path) as f:
        writer = Writer(f)
        writer.start(profile="", library=f"phalanx {__version__}")
        schema_ids: dict[str, int] = {}
        channels: dict[str, int] = {}
        for topic, (name, schema) in schemas.items():
            if name not in schema_ids:
                schema_ids[name] = writer.register_schema(
                    name=name, encoding="jsonschema", data=json.dumps(schema).encode()
                )
            channels[topic] = writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_ids[name]
            )
        writer.add_metadata("phalanx", attributes(ds))
        scenario = str(ds.attrs.get("scenario", ""))
        if scenario:
            writer.add_attachment(
                create_time=0, log_time=0, name="scenario.toml", media_type="application/toml",
                data=scenario.encode(),
            )  # fmt: skip
        sequence: dict[str, int] = dict.fromkeys(channels, 0)
        last = -1
        for topic, t, message in _mcap_messages(g, series, ns):
            writer.add_message(
                channel_id=channels[topic], log_time=t, publish_time=t, data=_dumps(message),
                sequence=sequence[topic],
            )  # fmt: skip
            sequence[topic] += 1
            count += 1
            if topic == "/tf":
                last += 1
                if last % every == 0:
                    on_progress(last / n_t)
        writer.finish()
    return count


# --- RRD ----------------------------------------------------------------------------------


def _rerun():
    try:
        import rerun as rr
    except ImportError:
        raise ExportError(
            f"export to RRD needs the rerun-sdk package, which is not installed: {INSTALL}"
        ) from None
    return rr


def _write_rrd(ds: xr.Dataset, path: Path, on_progress: Callable[[float], None]) -> int:
    rr = _rerun()
    g, series, ns = geometry(ds), robot_series(ds), time_ns(ds)
    times = ns.astype("timedelta64[ns]")
    rec = rr.RecordingStream("phalanx", make_default=False, make_thread_default=False)
    if not rec.is_enabled():
        raise ExportError("rerun's logging is disabled in this environment (RERUN=off)")
    rows = 0

    def columns(entity: str, mask: np.ndarray, cols: Any) -> None:
        nonlocal rows
        rec.send_columns(
            entity, indexes=[rr.TimeColumn("time", duration=times[mask])], columns=cols
        )
        rows += int(mask.sum())

    with atomic_path(path) as tmp:
        try:
            rec.save(tmp)
            name = str(ds.attrs.get("scenario_name", "")) or "phalanx result"
            rec.send_recording_name(name)
            rec.send_property("phalanx", rr.AnyValues(**attributes(ds)))
            scenario = str(ds.attrs.get("scenario", ""))
            if scenario:
                rec.log(
                    "scenario", rr.TextDocument(scenario, media_type=rr.MediaType.TEXT), static=True
                )
                rows += 1
            n_parts = len(g.robots) + 2
            for k, r in enumerate(g.robots):
                entity = f"{WORLD}/{robot_frame(r)}"
                ok = np.isfinite(g.x[:, k]) & np.isfinite(g.y[:, k]) & np.isfinite(g.theta[:, k])
                translation = np.stack([g.x[ok, k], g.y[ok, k], np.zeros(int(ok.sum()))], -1)
                columns(entity, ok, rr.Transform3D.columns(
                    translation=translation, quaternion=yaw_quaternion(g.theta[ok, k])
                ))  # fmt: skip
                color = np.round(np.array(_palette(k)) * 255).astype(np.uint8)
                rec.log(entity, rr.Arrows3D(vectors=[[g.arrow, 0.0, 0.0]], colors=[color],
                                            labels=[f"robot {r}"]), static=True)  # fmt: skip
                rows += 1
                for s in series[r]:
                    ok = np.isfinite(s.values)
                    entity = f"{robot_frame(r)}/{s.name}"
                    rec.log(entity, rr.SeriesLines(names=f"{s.name} [{s.units}]"), static=True)
                    columns(entity, ok, rr.Scalars.columns(scalars=s.values[ok]))
                    rows += 1
                on_progress((k + 1) / n_parts)
            ok = np.isfinite(g.start).all(-1) & np.isfinite(g.end).all(-1)  # (time, link)
            start = np.concatenate([g.start, np.zeros((*g.start.shape[:2], 1))], -1)[ok]
            end = np.concatenate([g.end, np.zeros((*g.end.shape[:2], 1))], -1)[ok]
            rgba = {
                flag: np.round(np.array(c) * 255).astype(np.uint8) for flag, c in LINK_RGBA.items()
            }
            colors = np.where(g.hit[ok][:, None], rgba[True], rgba[False])
            every_sample = np.ones(len(ns), dtype=bool)
            strips = rr.LineStrips3D.columns(strips=np.stack([start, end], 1), colors=colors)
            columns(f"{WORLD}/links", every_sample, strips.partition(ok.sum(1)))
            on_progress((n_parts - 1) / n_parts)
            rec.flush()
        finally:
            rec.disconnect()
    return rows


# --- the entry point ----------------------------------------------------------------------


def export_format(to: str | None, path: Path | None) -> str:
    """The format asked for: `to` ("mcap" or "rrd", any case), or else the suffix of
    `path`; an ExportError if neither names one."""
    if to is None:
        suffix = path.suffix.lower() if path is not None else ""
        found = [k for k, s in SUFFIXES.items() if s == suffix]
        if not found:
            raise ExportError(
                "give the format to export to: mcap (Foxglove) or rrd (rerun)"
                + (f"; {str(path)!r} names neither (.mcap, .rrd)" if path is not None else "")
            )
        return found[0]
    key = to.strip().lower()
    if key not in FORMATS:
        raise ExportError(f"unknown export format {to!r}: give mcap (Foxglove) or rrd (rerun)")
    return key


def require(to: str) -> None:
    """An ExportError naming the extra to install if the package of format `to` is missing."""
    (_mcap_writer if to == "mcap" else _rerun)()


def export_result(
    result: xr.Dataset | str | os.PathLike,
    path: str | os.PathLike | None = None,
    to: str | None = None,
    *,
    progress: Progress = False,
) -> Export:
    """Write a result for a robotics viewer: `to = "mcap"` for Foxglove (MCAP, JSON messages
    with Foxglove's schemas), `"rrd"` for rerun (a recording file). `result` is a result
    Dataset or the path of a result.nc (read with `open_result`); `path` the file to write
    (default: beside that result.nc, with the suffix .mcap or .rrd); `to` defaults to what
    the suffix of `path` says.

    Both carry every robot's pose as a transform from the frame "world" to "robot_<id>", the
    formation links (red while attacked) and every recorded quantity of every robot as a time
    series, at the result's sample times in nanoseconds from the start of the run
    (docs/export.md names every topic and entity). `progress`: True for a bar on stderr, or a
    function called with the fraction done. The file is written atomically.

    Needs the `export` extra (`pip install "phalanx[export]"`): without the package a format
    needs, or for an unknown format, raises ExportError (a PhalanxError); a result that cannot
    be read raises ResultError, a file that cannot be written OutputError."""
    source: Path | None = None
    if not isinstance(result, xr.Dataset):
        source = Path(result)
    out = Path(path) if path is not None else None
    fmt = export_format(to, out)
    require(fmt)
    if out is None:
        if source is None:
            raise ExportError("give the file to export to (a Dataset has no result.nc beside it)")
        out = source.with_suffix(SUFFIXES[fmt])
    ds = open_result(source) if source is not None else result
    assert isinstance(ds, xr.Dataset)
    if ds.sizes.get("time", 0) == 0:
        raise ExportError("the result has no samples to export")
    if out.is_dir():
        raise ExportError(f"{out} is a folder; give the file's name ({SUFFIXES[fmt]})")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot write {out}: {reason(exc)}; nothing was written") from None
    t = np.asarray(ds["time"].values, dtype=float)
    span = float(t[-1] - t[0]) if math.isfinite(t[-1] - t[0]) else 0.0
    write = _write_mcap if fmt == "mcap" else _write_rrd
    with run_bar(f"export {out.name}", span, progress) as on_progress:
        on_progress(0.0)
        count = write(ds, out, on_progress)
        on_progress(1.0)
    return Export(out, fmt, int(ds.sizes["time"]), count)
