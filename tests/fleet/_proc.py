"""The operating system's view of a fleet's processes, from Linux's /proc (tests/fleet)."""

from __future__ import annotations

from pathlib import Path


def _stat(pid: int) -> tuple[str, int, int] | None:
    """(state, parent's pid, start time) of a process; None if there is none of that pid."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text[text.rindex(")") + 2 :].split()  # after "pid (comm) "
    return fields[0], int(fields[1]), int(fields[19])


Process = tuple[int, int]  # (pid, start time): a pid that was reused is another process


def descendants(pid: int) -> set[Process]:
    """The living processes `pid` started, and theirs."""
    parents: dict[int, list[Process]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (st := _stat(int(entry.name))) and st[0] != "Z":
            parents.setdefault(st[1], []).append((int(entry.name), st[2]))
    out: set[Process] = set()
    todo = [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            out.add(child)
            todo.append(child[0])
    return out


def alive(processes: set[Process]) -> set[Process]:
    """Those of `processes` still running (a zombie has ended: only its exit status is left)."""
    out = set()
    for pid, start in processes:
        st = _stat(pid)
        if st is not None and st[0] != "Z" and st[2] == start:
            out.add((pid, start))
    return out


def naming(text: str) -> set[Process]:
    """The living processes whose command line holds `text` (a run's own keys folder)."""
    out = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        if text in cmdline and (st := _stat(int(entry.name))) and st[0] != "Z":
            out.add((int(entry.name), st[2]))
    return out
