"""Files that appear complete or not at all.

Every file phalanx writes (result.nc, figures, metrics.csv, report.md, scenario.toml,
animations, the output folder's manifest) is written to a hidden temporary file in the folder
it belongs in, flushed to the disk (fsync) and only then renamed to its name: the rename is
atomic on one file system, so a full disk, a kill or a crash leaves the earlier file under that
name intact and never a half-written one. The folder is fsynced after the rename, so the new
name survives a power loss too.

A write that fails (no space left, a read-only folder, no permission) raises OutputError: one
line naming the file and what is kept, exit code 1.
"""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, ClassVar

from .._errors import PhalanxError

PARTIAL = ".partial"  # the suffix of every temporary file: `.<name>.<random>.partial`


class OutputError(PhalanxError):
    """A file or output folder that could not be written (disk full, read-only, no
    permission); what was there before is kept. Exit code 1: like a failed computation, the
    input was fine."""

    exit_code: ClassVar[int] = 1

    def __init__(self, message: str, path: Path | None = None, why: str = "") -> None:
        super().__init__(message)
        self.path = path  # the file that could not be written, if one
        self.why = why  # why, in words ("no space left on the device")


def reason(exc: OSError) -> str:
    """An OSError in words, without the file name (the caller names the file)."""
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return "no space left on the device"
    return exc.strerror or str(exc) or type(exc).__name__


def _umask() -> int:
    """The process umask (read by setting it, so set back at once)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def fsync_dir(folder: Path) -> None:
    """Make the names in `folder` durable (a no-op where directories cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems do not sync directories; the rename itself is still atomic
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, kept: str = "") -> Iterator[Path]:
    """Yield a temporary path beside `path` for a writer that needs a name (ffmpeg); when
    the block ends normally the file is fsynced and renamed to `path`, otherwise removed.
    `kept` says what the user still has if it fails (default: the earlier file, if any)."""
    path = Path(path)
    try:
        fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=PARTIAL)
    except OSError as exc:
        raise OutputError(_failed(path, exc, kept), path, reason(exc)) from None
    tmp = Path(name)
    try:
        try:
            os.fchmod(fd, 0o666 & ~_umask())  # mkstemp's 0600 would make results private
        finally:
            os.close(fd)
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(_failed(path, exc, kept), path, reason(exc)) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, *, kept: str = "") -> Iterator[IO[bytes]]:
    """Yield a binary file that becomes `path` only if the block ends normally (flushed,
    fsynced, renamed); on any error or interrupt it is removed and `path` is untouched."""
    with atomic_path(path, kept=kept) as tmp, open(tmp, "wb") as f:
        yield f


def write_bytes(path: str | os.PathLike, data: bytes | memoryview, *, kept: str = "") -> Path:
    """`data` into `path`, atomically (see the module docstring)."""
    path = Path(path)
    with atomic_file(path, kept=kept) as f:
        f.write(data)
    return path


def write_text(path: str | os.PathLike, text: str, *, kept: str = "") -> Path:
    """`text` (UTF-8) into `path`, atomically."""
    return write_bytes(path, text.encode("utf-8"), kept=kept)


def _failed(path: Path, exc: OSError, kept: str) -> str:
    if not kept:
        kept = f"the earlier {path.name} is unchanged" if path.exists() else "nothing was written"
    return f"cannot write {path}: {reason(exc)}; {kept}"
