"""Files that are not what they claim, read by every command that reads a result.

A table of broken files (bytes, foreign or older formats, parts missing, a folder where the
file should be, an output folder its manifest marks incomplete or a file it does not vouch
for) x the commands `metrics`, `plot`, `animate`: each must end with one line naming what is
wrong and exit code 2, through the real console script. The refusal happens before anything
heavy is imported, so a case costs about a second.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from .harness import assert_clean, run_cli

pytestmark = pytest.mark.timeout(300)

GOOD_RUN = ("paper-sine", "--set", "sim.t_final=2", "--no-figures", "-q")


def shared_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One good run folder (result.nc, scenario.toml, the manifest) for every robustness
    module and worker of the session; made once, under a lock. Copy it before changing it."""
    from filelock import FileLock

    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    folder = root / "phalanx-good-run"
    with FileLock(str(root / "phalanx-good-run.lock")):
        if not (folder / "phalanx-manifest.json").is_file():
            proc = run_cli("run", *GOOD_RUN, "-o", str(folder), cwd=root, timeout=240)
            assert proc.returncode == 0, proc.stderr
    return folder


def _write(ds, path: Path) -> None:
    ds.to_netcdf(path, engine="h5netcdf")


def _garbage(good: Path, out: Path) -> None:
    out.write_bytes(np.random.default_rng(15).bytes(4096))


def _zeros(good: Path, out: Path) -> None:
    out.write_bytes(bytes(good.stat().st_size))


def _empty(good: Path, out: Path) -> None:
    out.write_bytes(b"")


def _truncated(good: Path, out: Path) -> None:
    data = good.read_bytes()
    out.write_bytes(data[: len(data) // 2])


def _corrupt_middle(good: Path, out: Path) -> None:
    """4 KiB of noise in the middle of the file (compressed data: zlib's checksum fails)."""
    data = bytearray(good.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 4096] = np.random.default_rng(16).bytes(4096)
    out.write_bytes(bytes(data))


def _foreign(good: Path, out: Path) -> None:
    import xarray as xr

    ds = xr.Dataset({"temperature": (("time",), np.arange(5.0))}, attrs={"source": "a model"})
    _write(ds, out)


def _netcdf3(good: Path, out: Path) -> None:
    from phalanx.io._results import load

    load(good)[["x", "y"]].to_netcdf(out, engine="scipy")  # NetCDF-3 (classic)


def _missing_variable(good: Path, out: Path) -> None:
    from phalanx.io._results import load

    _write(load(good).drop_vars(["e1", "tau"]), out)


def _no_samples(good: Path, out: Path) -> None:
    from phalanx.io._results import load

    _write(load(good).isel(time=slice(0, 0)), out)


def _only_leader(good: Path, out: Path) -> None:
    from phalanx.io._results import load

    _write(load(good).isel(robot=[0]), out)


def _directory(good: Path, out: Path) -> None:
    out.mkdir()
    (out / "something").write_text("x")


def _in_run_folder(change: Callable[[Path], None]) -> Callable[[Path, Path], None]:
    """A copy of the good run folder with `change` applied (out: its result.nc)."""

    def make(good: Path, out: Path) -> None:
        shutil.copytree(good.parent, out.parent, dirs_exist_ok=True)
        change(out.parent)

    return make


def _flip_bytes(folder: Path) -> None:
    data = bytearray((folder / "result.nc").read_bytes())
    data[len(data) // 3] ^= 0xFF  # one byte: the file may still parse, the checksum does not
    (folder / "result.nc").write_bytes(bytes(data))


def _half_switched(folder: Path) -> None:
    manifest = json.loads((folder / "phalanx-manifest.json").read_text())
    manifest["state"] = "writing"  # what SIGKILL between the renames of a commit leaves
    (folder / "phalanx-manifest.json").write_text(json.dumps(manifest))


def _garbage_manifest(folder: Path) -> None:
    (folder / "phalanx-manifest.json").write_text('{"files": ')


def _missing(good: Path, out: Path) -> None:
    pass


# id -> (how the file is made from the good result.nc, a fragment of the one error line)
BROKEN: dict[str, tuple[Callable[[Path, Path], None], str]] = {
    "garbage-bytes": (_garbage, "not a phalanx result: not a NetCDF-4"),
    "zeros": (_zeros, "not a phalanx result: not a NetCDF-4"),
    "empty": (_empty, "not a phalanx result: the file is empty"),
    "truncated": (_truncated, "not a phalanx result: not a readable NetCDF-4 file"),
    "corrupt-data": (_corrupt_middle, "not a phalanx result"),
    "foreign-netcdf4": (_foreign, "not written by phalanx"),
    "netcdf3": (_netcdf3, "it is a NetCDF-3 file"),
    "missing-variables": (_missing_variable, "it has no variables e1, tau"),
    "zero-time-samples": (_no_samples, "it has no time samples"),
    "only-the-leader": (_only_leader, "no follower"),
    "result-is-a-folder": (_directory, "is a folder, not a phalanx result file"),
    "damaged-in-run-folder": (_in_run_folder(_flip_bytes), "is not the file phalanx wrote"),
    "half-switched-folder": (_in_run_folder(_half_switched), "holds an incomplete output"),
    "damaged-manifest": (_in_run_folder(_garbage_manifest), "phalanx-manifest.json' is damaged"),
    "no-such-file": (_missing, "no such result file"),
}
COMMANDS = ("metrics", "plot", "animate")


@pytest.fixture(scope="module")
def broken(tmp_path_factory) -> dict[str, Path]:
    """Every broken file of the table, each as `<id>/result.nc` in a folder of its own."""
    good = shared_run(tmp_path_factory) / "result.nc"
    root = tmp_path_factory.mktemp("broken")
    paths = {}
    for case, (make, _) in BROKEN.items():
        (root / case).mkdir()
        make(good, root / case / "result.nc")
        paths[case] = root / case / "result.nc"
    return paths


def _args(command: str, path: Path, tmp: Path) -> tuple[str, ...]:
    if command == "metrics":
        return ("metrics", str(path))
    if command == "plot":
        return ("plot", str(path), "--out", str(tmp / "figures"))
    return ("animate", str(path), "-o", str(tmp / "a.gif"), "-q")


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("case", list(BROKEN))
def test_broken_result_is_refused_in_one_line(broken, case, command, tmp_path):
    proc = run_cli(*_args(command, broken[case], tmp_path), cwd=tmp_path, timeout=60)
    assert_clean(proc, 2, BROKEN[case][1])
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert not (tmp_path / "a.gif").exists() and not (tmp_path / "figures").exists()


def test_a_good_result_is_read(tmp_path_factory, tmp_path):
    """The table's control: the file all broken ones came from is read (plot reads it as the
    others do: tests/cli draws its figures)."""
    good = shared_run(tmp_path_factory) / "result.nc"
    for command in ("metrics", "animate"):
        proc = run_cli(*_args(command, good, tmp_path), cwd=tmp_path, timeout=180)
        assert_clean(proc, 0, "")
    assert (tmp_path / "a.gif").is_file()


@pytest.fixture
def read_only_folder(tmp_path):
    """A folder nobody may write into, root included (a read-only tmpfs where we may mount;
    otherwise permissions, which bind everyone but root)."""
    folder = tmp_path / "ro"
    folder.mkdir()
    if os.geteuid() == 0:
        mounted = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(folder)],
            capture_output=True,
            check=False,
        )
        if mounted.returncode != 0:
            pytest.skip(f"as root, and a read-only tmpfs cannot be mounted: {mounted.stderr!r}")
        try:
            yield folder
        finally:
            subprocess.run(["umount", str(folder)], check=False)
        return
    folder.chmod(0o555)
    try:
        yield folder
    finally:
        folder.chmod(0o755)


def test_animate_into_a_read_only_folder(tmp_path_factory, read_only_folder, tmp_path):
    good = shared_run(tmp_path_factory) / "result.nc"
    out = read_only_folder / "a.gif"
    proc = run_cli("animate", str(good), "-o", str(out), "-q", cwd=tmp_path, timeout=120)
    assert_clean(proc, 2, "is not writable")
    assert not out.exists()
