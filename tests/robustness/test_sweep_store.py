"""Damaged sweep stores, through the real console script: every damage x {summary, replay,
open_sweep} is refused with one line naming the chunk and the file; `--resume` recomputes a
damaged chunk (or remakes a damaged file of the plan) and ends with the store of an
uninterrupted sweep, bit for bit; what it cannot mend it refuses in one line.

One good store per module (6 runs of 0.2 s: ok, invalid and failed runs, 4 chunks, a kept full
series), copied for each damage.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import phalanx as px
from phalanx.sweep import _store as store

from .harness import Case, assert_clean, run_case, run_cli

pytestmark = pytest.mark.timeout(400)

SWEEP = """
name = "damaged"
base = "paper-sine"
set = ["sim.t_final=0.2"]
samples = 3
seed = 1
chunk_size = 2
metrics_t_start = 0.1
full_series = [0]

[grid]   # the second cell fails at once: robot 1 starts faster than sim.max_speed
"robots[1].velocity" = [[0.0, 0.0], [60.0, 0.0]]

[random]   # run 2 draws a negative damping: stored as invalid
"robots[1].params.d1" = { dist = "normal", mean = 5.0, std = 5.0 }

[traces]
vars = ["e1"]
rate = 10.0
"""
# chunks: 0 = runs 0..1 (ok), 1 = run 2 (invalid), 2 = runs 3..4, 3 = run 5 (failed)


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("good")
    (folder / "sweep.toml").write_text(SWEEP)
    proc = run_cli("sweep", "sweep.toml", "--out", "store", "--workers", "0", "-q", cwd=folder)
    assert proc.returncode == 0, proc.stderr
    assert "6/6 runs" in proc.stdout
    return folder


def copy_of(good: Path, tmp_path: Path) -> Path:
    """A copy of the good sweep (file and store) in tmp_path; the store is tmp_path/store."""
    shutil.copy(good / "sweep.toml", tmp_path / "sweep.toml")
    shutil.copytree(good / "store", tmp_path / "store")
    return tmp_path / "store"


def _delete(part: str) -> Callable[[Path], None]:
    return lambda s: (s / part).unlink()


def _write(part: str, data: bytes) -> Callable[[Path], None]:
    return lambda s: (s / part).write_bytes(data)


def _truncate(part: str) -> Callable[[Path], None]:
    def damage(s: Path) -> None:
        data = (s / part).read_bytes()
        (s / part).write_bytes(data[: len(data) // 2])

    return damage


def _flip(part: str) -> Callable[[Path], None]:
    def damage(s: Path) -> None:
        data = bytearray((s / part).read_bytes())
        data[len(data) // 2] ^= 0xFF
        (s / part).write_bytes(bytes(data))

    return damage


def _folder(part: str) -> Callable[[Path], None]:
    def damage(s: Path) -> None:
        (s / part).unlink()
        (s / part / "x").mkdir(parents=True)

    return damage


# id -> (damage, the fragment every reader prints)
DAMAGES: dict[str, tuple[Callable[[Path], None], str]] = {
    "status-chunk-deleted": (
        _delete("status/c/0/0"), "chunk 0 (runs 0..1): status/c/0/0 is missing"
    ),
    "metric-chunk-deleted": (
        _delete("rms_e1/c/0/0/0"), "chunk 0 (runs 0..1): rms_e1/c/0/0/0 is missing"
    ),
    "run-array-deleted": (_delete("run/c/0/0"), "damaged: run/c/0/0 is missing"),
    "trace-chunk-truncated": (
        _truncate("trace_e1/c/1/0/0/0"), "chunk 2 (runs 3..4): trace_e1/c/1/0/0/0 is damaged"
    ),
    "metric-byte-flipped": (
        _flip("peak_tau/c/1/0/0"), "chunk 2 (runs 3..4): peak_tau/c/1/0/0 is damaged"
    ),
    "array-zarr-json-garbage": (
        _write("rms_e1/zarr.json", b"{garbage"), "rms_e1/zarr.json is damaged"
    ),
    "root-zarr-json-garbage": (_write("zarr.json", b"\x00garbage"), "unreadable zarr.json"),
    "root-zarr-json-deleted": (_delete("zarr.json"), "damaged: zarr.json (the store's metadata)"),
    "chunk-replaced-by-folder": (
        _folder("status/c/1/1"), "chunk 3 (runs 5..5): status/c/1/1 is a folder, not a file"
    ),
    "unexpected-chunk-file": (_write("error/c/0/0", b"junk"), "error/c/0/0 is unexpected"),
    "manifest-deleted": (_delete("manifest.json"), "manifest.json is missing"),
    "manifest-garbage": (_write("manifest.json", b"[1, 2"), "unreadable manifest.json"),
    "full-series-deleted": (
        _delete("full/run-000000.nc"), "chunk 0 (runs 0..1): full/run-000000.nc is missing"
    ),
}  # fmt: skip


@pytest.mark.parametrize("name", list(DAMAGES))
def test_summary_and_open_sweep_refuse_a_damaged_store(good, tmp_path, name):
    damage, message = DAMAGES[name]
    out = copy_of(good, tmp_path)
    damage(out)
    with pytest.raises(px.StoreError) as info:
        px.open_sweep(out)
    assert message in str(info.value) and "\n" not in str(info.value)
    proc = run_case(Case(name, ("summary", "store"), 2, message), tmp_path)
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert not (out / "summary").exists()  # nothing drawn from a damaged store


@pytest.mark.parametrize(
    "name", ["status-chunk-deleted", "run-array-deleted", "trace-chunk-truncated"]
)
def test_replay_refuses_a_damaged_store(good, tmp_path, name):
    damage, message = DAMAGES[name]
    out = copy_of(good, tmp_path)
    damage(out)
    run_case(Case(name, ("replay", "store", "1", "--out", "r"), 2, message, must_not_exist=("r",)),
             tmp_path)  # fmt: skip


def test_harmless_strays_are_ignored(good, tmp_path):
    """A folder beyond the chunk grid and a foreign folder at the root change no result."""
    out = copy_of(good, tmp_path)
    (out / "status" / "c" / "7" / "0").mkdir(parents=True)
    (out / "junk" / "c").mkdir(parents=True)
    proc = run_cli("summary", "store", "--json", cwd=tmp_path)
    assert_clean(proc, 0, "wrote: ")
    assert json.loads(proc.stdout)["completed"] == 6


def test_replay_of_an_invalid_run_says_why(good, tmp_path):
    out = copy_of(good, tmp_path)
    run_case(
        Case("replay-invalid", ("replay", "store", "2", "--out", "r"), 2,
             "run 2 of 'store' is stored as invalid, so there is nothing to replay: run 2: "
             "robots[1].params.d1"),
        tmp_path,
    )  # fmt: skip
    assert out.is_dir()


def _results(out: Path) -> dict[str, np.ndarray]:
    ds = px.open_sweep(out)
    return {
        str(n): (store.bits(v.values) if v.dtype.kind == "f" else v.values)
        for n, v in ds.data_vars.items()
    }


def _same_as(good: Path, out: Path) -> None:
    """Every run present once, every stored value bit-identical to the good store's."""
    assert store.damage(out) == []
    mine, ref = _results(out), _results(good / "store")
    assert set(mine) == set(ref)
    for name in ref:
        np.testing.assert_array_equal(mine[name], ref[name], err_msg=name)
    assert list(px.open_sweep(out).run.values) == list(range(6))


def test_resume_recomputes_damaged_chunks(good, tmp_path):
    """Three chunks damaged three ways: recomputed (and said so), the rest kept."""
    out = copy_of(good, tmp_path)
    for name in ("status-chunk-deleted", "trace-chunk-truncated", "chunk-replaced-by-folder"):
        DAMAGES[name][0](out)
    proc = run_cli("sweep", "sweep.toml", "--out", "store", "--resume", "--workers", "0", "-q",
                   cwd=tmp_path)  # fmt: skip
    assert_clean(proc, 0, "warning: recomputing chunk 0 (runs 0..1): status/c/0/0 is missing")
    assert "recomputing chunk 2 (runs 3..4)" in proc.stderr
    assert "recomputing chunk 3 (runs 5..5)" in proc.stderr
    assert "6/6 runs in store (5 now" in proc.stdout
    _same_as(good, out)


def test_resume_remakes_damaged_files_of_the_plan(good, tmp_path):
    """A lost `run` chunk and a garbage array zarr.json are remade from the plan (their hash is
    the recorded one); nothing needs computing."""
    out = copy_of(good, tmp_path)
    DAMAGES["run-array-deleted"][0](out)
    DAMAGES["array-zarr-json-garbage"][0](out)
    DAMAGES["full-series-deleted"][0](out)
    proc = run_cli("sweep", "sweep.toml", "--out", "store", "--resume", "--workers", "0", "-q",
                   cwd=tmp_path)  # fmt: skip
    assert_clean(proc, 0, "warning: restored run/c/0/0 (remade from the sweep plan)")
    assert "restored rms_e1/zarr.json" in proc.stderr
    assert "recomputing chunk 0 (runs 0..1): full/run-000000.nc is missing" in proc.stderr
    _same_as(good, out)
    assert (out / "full" / "run-000000.nc").is_file()


def _files(out: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(out)): p.read_bytes()
        for p in out.rglob("*")
        if p.is_file() and p.name not in (store.LOCK, store.LOCK_OWNER)
    }


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("root-zarr-json-garbage", "unreadable zarr.json"),
        ("root-zarr-json-deleted", "zarr.json (the store's metadata) is missing"),
        ("manifest-deleted", "manifest.json is missing, so none of its computed runs can be"),
        ("manifest-garbage", "unreadable manifest.json"),
    ],
)
def test_resume_refuses_what_it_cannot_mend(good, tmp_path, name, message):
    out = copy_of(good, tmp_path)
    DAMAGES[name][0](out)
    before = _files(out)
    run_case(Case(name, ("sweep", "sweep.toml", "--out", "store", "--resume", "-q"), 2, message),
             tmp_path)  # fmt: skip
    assert _files(out) == before  # nothing touched


def test_a_store_of_format_2_is_refused_with_what_to_do(good, tmp_path):
    out = copy_of(good, tmp_path)
    meta = json.loads((out / "zarr.json").read_text())
    meta["attributes"]["format"] = "phalanx-sweep/2"
    (out / "zarr.json").write_text(json.dumps(meta))
    (out / "manifest.json").unlink()
    for args in (("summary", "store"), ("replay", "store", "0"),
                 ("sweep", "sweep.toml", "--out", "store", "--resume")):  # fmt: skip
        proc = run_cli(*args, cwd=tmp_path)
        assert_clean(proc, 2, "'phalanx-sweep/2', without the checksums")
        assert "run the sweep again into a new --out" in proc.stderr
