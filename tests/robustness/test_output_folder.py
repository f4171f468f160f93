"""An output folder is one unit, and every file appears complete or not at all.

Through the console script: a run into a folder that holds an earlier run (with figures, the
user's own file, a staging folder a killed run left) leaves exactly the new run's files and the
user's file, under a complete manifest; `--no-figures` leaves no earlier figure behind; so does
`compare` with fewer controllers than the earlier comparison. In process: what the folder holds
when a write fails at each step (io/_folder.py, io/_atomic.py).
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
from pathlib import Path

import pytest

from phalanx.io import _atomic, _folder
from phalanx.io._atomic import OutputError
from phalanx.io._folder import MANIFEST, OutputFolder
from phalanx.io._results import load, open_result, save

from .harness import assert_clean, run_cli
from .test_broken_results import shared_run

pytestmark = pytest.mark.timeout(300)

SHORT = ("--set", "sim.t_final=1", "-q")


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _leftovers(folder: Path) -> list[Path]:
    """Temporary files and staging folders: none may outlive a command that ended."""
    return [p for p in folder.rglob("*") if p.name.endswith(".partial") or "staging" in p.name]


def _manifest(folder: Path) -> dict:
    return json.loads((folder / MANIFEST).read_text())


@pytest.fixture
def earlier_run(tmp_path_factory, tmp_path) -> Path:
    """A copy of a good run, with the figures of an earlier run (an impulse run's Fig. 8
    too), the user's own notes, and the staging folder of a run that was SIGKILLed."""
    folder = tmp_path / "out"
    shutil.copytree(shared_run(tmp_path_factory), folder)
    for name in ("fig3_trajectories.png", "fig5_torques.png", "fig8_impulse.png"):
        (folder / name).write_bytes(b"\x89PNG an earlier figure")
    (folder / "notes.txt").write_text("mine")
    dead = folder / ".phalanx-staging-999999999-abc"  # no such pid
    dead.mkdir()
    (dead / "result.nc").write_bytes(b"half")
    return folder


def test_a_run_without_figures_replaces_the_whole_earlier_run(earlier_run, tmp_path):
    before = _sha(earlier_run / "result.nc")
    proc = run_cli("run", "paper-sine", *SHORT, "--no-figures", "-o", str(earlier_run),
                   cwd=tmp_path, timeout=280)  # fmt: skip
    assert_clean(proc, 0, "")
    names = sorted(p.name for p in earlier_run.iterdir())
    assert names == sorted([MANIFEST, "notes.txt", "result.nc", "scenario.toml"]), names
    assert (earlier_run / "notes.txt").read_text() == "mine"
    manifest = _manifest(earlier_run)
    assert manifest["state"] == "complete" and manifest["status"] == "ok"
    assert sorted(manifest["files"]) == ["result.nc", "scenario.toml"]
    assert _sha(earlier_run / "result.nc") != before
    ds = open_result(earlier_run / "result.nc")
    assert float(ds.time[-1]) == 1.0
    assert "t_final = 1.0" in (earlier_run / "scenario.toml").read_text()
    assert _leftovers(earlier_run) == []


def test_compare_with_fewer_controllers_leaves_no_earlier_run(tmp_path):
    folder = tmp_path / "cmp"
    for kind in ("secure", "sliding-mode"):  # an earlier comparison's runs
        (folder / kind).mkdir(parents=True)
        (folder / kind / "result.nc").write_bytes(b"old")
        (folder / kind / "scenario.toml").write_text("old")
    (folder / "compare_errors.png").write_bytes(b"old")
    listed = {f"{k}/{n}": {"bytes": 3, "sha256": "0"} for k in ("secure", "sliding-mode")
              for n in ("result.nc", "scenario.toml")}  # fmt: skip
    (folder / MANIFEST).write_text(json.dumps(
        {"format": _folder.FORMAT, "state": "complete", "files": listed}))  # fmt: skip
    proc = run_cli("compare", "paper-sine", "--controllers", "secure,kinematic", *SHORT,
                   "--no-figures", "-o", str(folder), cwd=tmp_path, timeout=280)  # fmt: skip
    assert_clean(proc, 0, "")
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        [MANIFEST, "kinematic", "metrics.csv", "report.md", "secure"])  # fmt: skip
    files = _manifest(folder)["files"]
    assert sorted(files) == ["kinematic/result.nc", "kinematic/scenario.toml", "metrics.csv",
                             "report.md", "secure/result.nc", "secure/scenario.toml"]  # fmt: skip
    assert open_result(folder / "secure" / "result.nc").attrs["status"] == "ok"
    assert _leftovers(folder) == []


# ---- in process: each step of a write that fails ----


def _enospc(*args, **kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")


def test_save_that_fails_keeps_the_earlier_file(tmp_path_factory, tmp_path, monkeypatch):
    good = shared_run(tmp_path_factory) / "result.nc"
    target = tmp_path / "result.nc"
    shutil.copy(good, target)
    before = _sha(target)
    ds = load(good)
    monkeypatch.setattr(_atomic.os, "fsync", _enospc)  # the disk fills before the data is safe
    with pytest.raises(OutputError, match=r"no space left on the device; the earlier result\.nc"):
        save(ds, target)
    assert _sha(target) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.nc"]


def _stage(unit: OutputFolder, text: str) -> None:
    (unit.staging / "result.nc").write_text(text)
    (unit.staging / "scenario.toml").write_text(text)


def test_a_write_that_never_commits_leaves_the_folder_as_it_was(tmp_path):
    folder = tmp_path / "out"
    with OutputFolder(folder, "run") as unit:
        _stage(unit, "first")
        unit.commit()
    snapshot = {p.name: p.read_bytes() for p in folder.iterdir()}
    with pytest.raises(RuntimeError), OutputFolder(folder, "run") as unit:
        _stage(unit, "second")
        raise RuntimeError("the simulation crashed")
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == snapshot
    assert _leftovers(folder) == []


def test_a_commit_split_by_a_crash_is_marked_incomplete(tmp_path, monkeypatch):
    """SIGKILL between two renames of a commit (here: the second rename fails) leaves the
    manifest in state "writing": readers refuse the folder."""
    folder = tmp_path / "out"
    with OutputFolder(folder, "run") as unit:
        _stage(unit, "first")
        unit.commit()
    real = os.replace
    calls = []

    def second_fails(src, dst):
        calls.append(dst)
        if len(calls) == 3:  # 1: the "writing" manifest, 2: result.nc, 3: scenario.toml
            raise OSError(errno.EIO, "Input/output error")
        return real(src, dst)

    monkeypatch.setattr(_folder.os, "replace", second_fails)
    with pytest.raises(OutputError, match="marks it incomplete"), OutputFolder(folder, "run") as u:
        _stage(u, "second")
        u.commit()
    monkeypatch.undo()
    assert _manifest(folder)["state"] == "writing"
    from phalanx.io._folder import check_result_file

    with pytest.raises(Exception, match="holds an incomplete output"):
        check_result_file(folder / "result.nc")


def test_saving_over_a_run_result_withdraws_the_manifest_entry(tmp_path_factory, tmp_path):
    folder = tmp_path / "out"
    shutil.copytree(shared_run(tmp_path_factory), folder)
    ds = load(folder / "result.nc")
    save(ds.isel(time=slice(0, 50)), folder / "result.nc")  # the user's own edit of the run
    assert "result.nc" not in _manifest(folder)["files"]
    assert open_result(folder / "result.nc").sizes["time"] == 50


def test_a_signal_during_the_switch_waits_until_it_is_done(tmp_path, monkeypatch):
    """SIGTERM arriving between the renames of a commit is held back: the folder is switched
    completely, then the interrupt is raised, saying so."""
    import signal

    from phalanx.io._interrupt import Interrupted, signals_as_interrupts

    folder = tmp_path / "out"
    real = os.replace

    def replace_and_signal(src, dst):
        if Path(dst).name == "result.nc":
            os.kill(os.getpid(), signal.SIGTERM)  # handled at once: the handler must wait
        return real(src, dst)

    monkeypatch.setattr(_folder.os, "replace", replace_and_signal)
    with signals_as_interrupts(), pytest.raises(Interrupted) as info:
        with OutputFolder(folder, "run") as u:
            _stage(u, "new")
            u.commit()
    assert info.value.signum == signal.SIGTERM
    assert info.value.note == f"{folder} holds the new run, complete"
    assert _manifest(folder)["state"] == "complete"
    assert (folder / "result.nc").read_text() == "new"


def test_only_phalanx_files_are_removed(tmp_path):
    """`--out .` in the user's project: their report.md, notes and folders stay; an older
    phalanx's figures (no manifest) and the earlier run's listed files go."""
    folder = tmp_path / "project"
    (folder / "src").mkdir(parents=True)
    for name in ("report.md", "metrics.csv", "notes.txt", "fig4_formation_errors.pdf"):
        (folder / name).write_text("the user's")
    with OutputFolder(folder, "run") as unit:
        _stage(unit, "new")
        unit.commit()
    names = sorted(p.name for p in folder.iterdir())
    assert names == sorted([MANIFEST, "metrics.csv", "notes.txt", "report.md", "result.nc",
                            "scenario.toml", "src"])  # fmt: skip


def test_an_interrupted_comparison_keeps_the_finished_runs(tmp_path, monkeypatch):
    """Ctrl-C during the second controller's run (the simulation stood in for): the first
    run is committed, marked interrupted; no tables, figures or report of half a comparison."""
    from phalanx.io._interrupt import Interrupted
    from phalanx.sweep import _compare

    calls = []

    def fake_run(scn, kind, folder, on_progress):
        calls.append(kind)
        if len(calls) == 2:
            raise KeyboardInterrupt
        (folder / kind).mkdir(parents=True)
        (folder / kind / "scenario.toml").write_text(scn.to_toml())
        (folder / kind / "result.nc").write_bytes(b"a finished run")
        return None

    monkeypatch.setattr(_compare, "_run", fake_run)
    folder = tmp_path / "cmp"
    with pytest.raises(Interrupted) as info:
        _compare.compare("paper-sine", ["secure", "kinematic", "exact-model"], out=folder)
    assert calls == ["secure", "kinematic"]
    assert info.value.note.startswith(f"the runs of secure are in {folder}")
    manifest = _manifest(folder)
    assert manifest["state"] == "complete" and manifest["status"] == "interrupted"
    assert sorted(manifest["files"]) == ["secure/result.nc", "secure/scenario.toml"]
    assert sorted(p.name for p in folder.iterdir()) == sorted([MANIFEST, "secure"])
