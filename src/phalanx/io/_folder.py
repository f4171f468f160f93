"""An output folder (`phalanx run --out`, `phalanx compare --out`) as one unit: it holds the
files of one run, complete, or says that it does not.

How: a run writes every file into a hidden staging folder inside the output folder
(`.phalanx-staging-<pid>-<random>/`, on the same file system, so that moving a file out is a
rename). While it simulates, the output folder still holds the earlier run, untouched: a kill,
a full disk or a crash then loses only the new run. When everything is written, `commit`
switches the folder over in a few renames, with SIGINT/SIGTERM/SIGHUP held back: it writes
the manifest `phalanx-manifest.json` with `"state": "writing"`, removes the earlier run's files
(those its manifest lists, and any figure under a name phalanx gives), renames the new files
into place and rewrites the manifest with `"state": "complete"`, the size and SHA-256 of
every file and the run's status. Files of other names (the user's notes, a plot of their own)
are left alone.

Why not build a sibling folder and swap it for the old one: the output folder may be the
current directory, a mount point or a folder whose parent is not writable, and the user's own
files in it would have to be carried over; the staging folder inside it has none of these
problems, and the manifest marks the one short window (the renames) that SIGKILL could split.

Readers (`open_result`, so `phalanx metrics`, `plot`, `animate`) check the manifest of the
folder a result is in (or of its parent, for a comparison's `<kind>/result.nc`): a folder
whose manifest is not "complete" is refused (its files may be of two runs), and so is a result
whose size or checksum differs from the manifest's. A folder without a manifest (a file saved
with `phalanx.save`, a folder of an older phalanx) is read as it is.
"""

from __future__ import annotations

import contextlib
import datetime
import hashlib
import json
import os
import re
import shutil
import signal
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from .._errors import ResultError
from ._atomic import OutputError, fsync_dir, reason, write_text
from ._interrupt import Interrupted, deferred, received

MANIFEST = "phalanx-manifest.json"
FORMAT = "phalanx-output-folder/1"
STAGING_PREFIX = ".phalanx-staging-"
# figures of a run or comparison: removed by the next run even where no manifest lists them (a
# folder of an older phalanx), as no one else names files so; other files only if the earlier
# run's manifest lists them (a user's own report.md in `--out .` is left alone)
OWN_NAMES = re.compile(r"(fig[3-8]_[a-z_]+|compare_[a-z_]+)\.(png|pdf|svg)")


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _entry(path: Path) -> dict[str, Any]:
    return {"bytes": path.stat().st_size, "sha256": _sha256(path)}


def read_manifest(folder: Path) -> dict[str, Any] | None:
    """The manifest of `folder` (None if it has none); ResultError if it is unreadable."""
    path = folder / MANIFEST
    if not path.exists():
        return None
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(manifest, dict) or not isinstance(manifest.get("files"), dict):
            raise ValueError("no file list")
        if manifest.get("format") != FORMAT:
            raise ValueError(f"format {manifest.get('format')!r}, not {FORMAT!r}")
    except (OSError, ValueError) as exc:
        raise ResultError(
            f"{str(path)!r} is damaged ({exc}): the files of {str(folder)!r} cannot be told "
            f"complete; run again, or delete {MANIFEST} to read them anyway"
        ) from None
    return manifest


def _write_manifest(folder: Path, manifest: dict[str, Any]) -> None:
    write_text(folder / MANIFEST, json.dumps(manifest, indent=1, sort_keys=True) + "\n")


def check_result_file(path: Path) -> None:
    """Refuse a result file that its output folder's manifest does not vouch for: the folder
    was left half switched between two runs, or the file changed since it was written."""
    for folder, rel in ((path.parent, path.name), (path.parent.parent, f"{path.parent.name}/"
                                                   f"{path.name}")):  # fmt: skip
        manifest = read_manifest(folder)
        if manifest is None:
            continue
        if manifest.get("state") != "complete":
            raise ResultError(
                f"{str(folder)!r} holds an incomplete output (it was interrupted while its "
                f"files were being replaced, so they may be of two runs): run again, or delete "
                f"{MANIFEST} to read {path.name} anyway"
            )
        entry = manifest["files"].get(rel)
        if entry is None:
            return  # not one of the run's files: read it as a file of its own
        if (
            not isinstance(entry, dict)
            or entry.get("bytes") != path.stat().st_size
            or (entry.get("sha256") != _sha256(path))
        ):
            raise ResultError(
                f"{str(path)!r} is not the file phalanx wrote there (its size or checksum "
                f"differs from {MANIFEST}: damaged or replaced since); run again, or delete "
                f"{MANIFEST} to read it anyway"
            )
        return


def forget(path: Path) -> None:
    """`path` is being replaced outside a run (phalanx.save to a run's result.nc): its
    folder's manifest stops vouching for it."""
    for folder, rel in ((path.parent, path.name), (path.parent.parent, f"{path.parent.name}/"
                                                   f"{path.name}")):  # fmt: skip
        try:
            manifest = read_manifest(folder)
        except ResultError:
            return
        if manifest is not None and rel in manifest["files"]:
            del manifest["files"][rel]
            _write_manifest(folder, manifest)
            return


def record(folder: Path, paths: Iterable[Path], source: Path) -> None:
    """Add files drawn from the run's own result (`phalanx plot`, `animate` into the run
    folder) to its manifest, so the next run replaces them with the rest; nothing happens if
    `source` is not that folder's checked result."""
    try:
        manifest = read_manifest(folder)
    except ResultError:
        return
    if manifest is None or manifest.get("state") != "complete":
        return
    try:
        rel_source = source.resolve().relative_to(folder.resolve()).as_posix()
    except ValueError:
        return
    if rel_source not in manifest["files"]:
        return
    for p in paths:
        try:
            rel = p.resolve().relative_to(folder.resolve()).as_posix()
        except ValueError:
            continue
        manifest["files"][rel] = _entry(p)
    _write_manifest(folder, manifest)


def _inside(rel: object) -> bool:
    """Whether a manifest's file name stays inside its folder (a damaged or hand-edited
    manifest must not make a run remove files elsewhere)."""
    if not isinstance(rel, str) or not rel:
        return False
    parts = Path(rel).parts
    return not Path(rel).is_absolute() and ".." not in parts


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True  # someone else's process
    return True


def _remove_stale_staging(folder: Path) -> None:
    """Staging folders left by a killed run (their process is gone) are removed."""
    for p in folder.glob(f"{STAGING_PREFIX}*"):
        pid = p.name[len(STAGING_PREFIX) :].split("-", 1)[0]
        if p.is_dir() and pid.isdigit() and not _pid_alive(int(pid)):
            shutil.rmtree(p, ignore_errors=True)


@contextlib.contextmanager
def _locked(folder: Path) -> Iterator[None]:
    """An exclusive lock on `folder` (two commits into one folder never interleave)."""
    try:
        import fcntl
    except ImportError:  # not POSIX
        yield
        return
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        yield
        return
    try:
        with contextlib.suppress(OSError):  # a file system without locks: go on without
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def blocked(folder: Path, names: Iterable[str]) -> str | None:
    """Why a file could not take its name in `folder` (a folder is in the way), if so: to say
    before a run starts rather than after it has computed."""
    for name in names:
        p = folder / name
        if p.is_dir() and not p.is_symlink():
            return f"{p} is a folder: phalanx writes a file of that name there; rename or remove it"
    return None


class OutputFolder:
    """The write of one run (or comparison) into `folder`: files go into `staging`, then
    `commit` switches the folder over (see the module docstring); leaving the block without a
    commit removes the staging folder and leaves `folder` as it was."""

    def __init__(self, folder: str | os.PathLike, command: str) -> None:
        self.folder = Path(folder)
        self.command = command
        self.staging = self.folder  # set in __enter__
        self.committed = False

    def __enter__(self) -> OutputFolder:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            _remove_stale_staging(self.folder)
            self.staging = Path(
                tempfile.mkdtemp(dir=self.folder, prefix=f"{STAGING_PREFIX}{os.getpid()}-")
            )
        except OSError as exc:
            raise OutputError(
                f"cannot write into {self.folder}: {reason(exc)}; nothing was written"
            ) from None
        return self

    def __exit__(self, kind: object, exc: object, tb: object) -> None:
        shutil.rmtree(self.staging, ignore_errors=True)  # frees the space of a full disk
        if isinstance(exc, OutputError) and not self.committed and exc.path is not None:
            try:  # name the file the user asked for, not its staged copy
                shown = self.folder / exc.path.relative_to(self.staging)
            except ValueError:
                return
            raise OutputError(f"cannot write {shown}: {exc.why}; {self.unchanged()}") from None

    def unchanged(self) -> str:
        """What the folder holds while this write is not committed, for a message."""
        try:
            manifest = read_manifest(self.folder)
        except ResultError:
            manifest = None
        if manifest is not None or (self.folder / "result.nc").exists():
            return f"{self.folder} still holds the earlier run, unchanged"
        return f"nothing was written to {self.folder}"

    def target_problem(self, names: Iterable[str]) -> str | None:
        """Why a file of this run could not take its name (a folder is in the way), if so."""
        return blocked(self.folder, names)

    def commit(self, status: str = "ok", note: str = "") -> list[Path]:
        """Switch the folder to the staged files; returns their final paths. `status` (ok,
        failed, interrupted) and `note` go into the manifest."""
        staged = sorted(p for p in self.staging.rglob("*") if p.is_file())
        files = {p.relative_to(self.staging).as_posix(): _entry(p) for p in staged}
        problem = self.target_problem(files)
        if problem is not None:
            raise OutputError(f"{problem}; {self.unchanged()}")
        manifest = {
            "format": FORMAT,
            "command": self.command,
            "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "state": "writing",
            "status": status,
            "note": note,
            "files": files,
        }
        try:
            old = read_manifest(self.folder)
        except ResultError:
            old = None
        earlier = {rel for rel in old["files"] if _inside(rel)} if old is not None else set()
        earlier |= {p.name for p in self.folder.iterdir() if OWN_NAMES.fullmatch(p.name)}
        started = False  # whether the folder has begun to change
        try:
            with deferred(), _locked(self.folder):
                _write_manifest(self.folder, manifest)  # from here on: marked incomplete
                started = True
                for rel in sorted(earlier - set(files)):
                    self._remove(rel)
                subfolders = set()
                for rel in files:
                    target = self.folder / rel
                    target.parent.mkdir(parents=True, exist_ok=True)
                    os.replace(self.staging / rel, target)
                    subfolders.add(target.parent)
                for sub in subfolders:
                    fsync_dir(sub)
                manifest["state"] = "complete"
                _write_manifest(self.folder, manifest)
                self.committed = True
        except KeyboardInterrupt as exc:  # held back during the switch, raised once it was done
            if not self.committed:
                raise
            signum = getattr(exc, "signum", None) or received() or signal.SIGINT
            note = getattr(exc, "note", "") or f"{self.folder} holds the new run, complete"
            raise Interrupted(signum, note) from None
        except (OutputError, OSError) as exc:
            why = exc.why if isinstance(exc, OutputError) else reason(exc)
            if not started:
                raise OutputError(
                    f"cannot write {self.folder / MANIFEST}: {why}; {self.unchanged()}"
                ) from None
            raise OutputError(
                f"cannot switch {self.folder} to the new run: {why}; its {MANIFEST} marks it "
                "incomplete"
            ) from None
        return [self.folder / rel for rel in files]

    def _remove(self, rel: str) -> None:
        """Remove an earlier run's file, and its subfolder if that is left empty."""
        p = self.folder / rel
        if p.is_dir() and not p.is_symlink():
            return  # not a file phalanx wrote
        p.unlink(missing_ok=True)
        if p.parent != self.folder:
            with contextlib.suppress(OSError):
                p.parent.rmdir()  # only if empty
