"""The manifest of a sweep store: what the store holds, with a sha256 of every file, written last.

`STORE/manifest.json`:

    {"format": "phalanx-sweep/3",
     "results": [the per-run arrays: status, error, num_steps, metrics, traces],
     "fixed":  {file: sha256 or null},   written when the store was created: the root and every
                                         array's zarr.json, every chunk of what the plan fixes
                                         (run, cell, draw, overrides, the coordinates)
     "chunks": {"3": {"runs": [6, 7], "files": {file: sha256 or null}}}}

(`null`: Zarr stores no file for a chunk that is all fill value, and none may appear.) A sweep
chunk is complete when, and only when, its entry is in the manifest; the manifest is rewritten
(temporary file + rename) after each chunk's files are in place, so whatever stops the writer,
a chunk is either listed with the hashes of complete files or not listed and recomputed by
`--resume`. Damage done later (a file deleted, truncated, replaced by a folder or by other bytes)
shows as a file whose hash differs: readers refuse the store, naming the chunk and the file, and
`--resume` recomputes the chunk. The hashes are of the stored bytes, not of decoded values: the
check needs no decoder (a garbage file cannot crash it) and sees exactly what a disk or a user
changed.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

from .._errors import StoreError

NAME = "manifest.json"
FOLDER = "a folder"  # what a file's state is when a folder stands in its place
UNREADABLE = "unreadable"


def file_state(path: Path) -> str | None:
    """sha256 of a file's bytes, None if there is no file, FOLDER if a folder is there."""
    if path.is_dir():
        return FOLDER
    try:
        with path.open("rb") as f:
            return hashlib.file_digest(f, "sha256").hexdigest()
    except FileNotFoundError:
        return None
    except OSError as exc:
        return f"{UNREADABLE} ({exc.strerror or exc})"


def states(root: Path, files: list[str]) -> dict[str, str | None]:
    return {f: file_state(root / f) for f in files}


def new(fmt: str, results: list[str], fixed: dict[str, str | None]) -> dict:
    return {"format": fmt, "results": results, "fixed": fixed, "chunks": {}}


def save(root: Path, manifest: dict) -> None:
    """Write the manifest atomically: a reader sees the old one or the new one, never half."""
    fd, tmp = tempfile.mkstemp(dir=root, prefix=".manifest-", suffix=".partial")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(manifest, f, separators=(",", ":"))
        os.replace(tmp, root / NAME)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load(root: Path) -> dict:
    """The manifest; a StoreError if it is missing or is not one."""
    path = root / NAME
    if not path.exists():
        raise StoreError(f"{str(root)!r} is damaged: {NAME} is missing")
    try:
        manifest = json.loads(path.read_text())
        chunks = manifest["chunks"]
        ok = (
            isinstance(manifest["fixed"], dict)
            and isinstance(manifest["results"], list)
            and isinstance(chunks, dict)
            and all(_is_entry(k, v) for k, v in chunks.items())
        )
    except (OSError, UnicodeDecodeError, ValueError, TypeError, KeyError) as exc:
        raise StoreError(f"{str(root)!r} is damaged: unreadable {NAME} ({exc})") from None
    if not ok:
        raise StoreError(f"{str(root)!r} is damaged: {NAME} is not a sweep store's manifest")
    return manifest


def _is_entry(key: object, entry: object) -> bool:
    return (
        isinstance(key, str)
        and key.isdigit()
        and isinstance(entry, dict)
        and isinstance(entry.get("files"), dict)
        and isinstance(entry.get("runs"), list)
        and len(entry["runs"]) == 2
    )


@dataclass(frozen=True)
class Damage:
    """One file of a store that is not what the manifest recorded."""

    part: str  # the file, relative to the store
    problem: str  # "missing", "damaged (...)", "a folder, not a file", "unexpected"
    chunk: int | None = None  # None: a file written when the store was created
    runs: tuple[int, int] | None = None

    def __str__(self) -> str:
        where = f"chunk {self.chunk} (runs {self.runs[0]}..{self.runs[1]}): " if self.runs else ""
        return f"{where}{self.part} is {self.problem}"


def _compare(root: Path, files: dict, chunk: int | None, runs) -> list[Damage]:
    out = []
    for part, want in files.items():
        have = file_state(root / part)
        if have == want:
            continue
        if have is None:
            problem = "missing"
        elif have == FOLDER:
            problem = "a folder, not a file"
        elif have.startswith(UNREADABLE):
            problem = have
        elif want is None:
            problem = "unexpected (the manifest records no file there)"
        else:
            problem = "damaged (its checksum differs from the manifest's)"
        out.append(Damage(part, problem, chunk, runs))
    return out


def verify(root: Path, manifest: dict) -> list[Damage]:
    """Every file of the store that is not what the manifest recorded, fixed files first."""
    damage = _compare(root, manifest["fixed"], None, None)
    for key, entry in sorted(manifest["chunks"].items(), key=lambda kv: int(kv[0])):
        runs = (int(entry["runs"][0]), int(entry["runs"][1]))
        damage += _compare(root, entry["files"], int(key), runs)
    return damage


def describe(root: Path, damage: list[Damage]) -> str:
    """The first damage and how many more, for a one-line message."""
    more = f" (and {len(damage) - 1} more damaged part(s))" if len(damage) > 1 else ""
    return f"{str(root)!r} is damaged: {damage[0]}{more}"
