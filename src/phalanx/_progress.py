"""Progress bars (rich, on stderr) for the library's long calls: one run, a comparison, a sweep.

A call shows none unless asked (`progress=True`); `progress` may also be a function, which is
then called with the fraction done (a run, a comparison) or with each finished chunk's result
(a sweep) instead of drawing a bar. Only the bar goes to stderr: results are returned, not
printed.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from typing import Any

Progress = bool | Callable[[float], None]


def stderr_console():
    from rich.console import Console

    return Console(stderr=True, soft_wrap=True)


@contextlib.contextmanager
def run_bar(name: str, t_final: float, progress: Progress) -> Iterator[Callable[[float], None]]:
    """A bar for one run of `t_final` simulated seconds; yields the callback the simulator calls
    after each integration chunk with the fraction of [0, t_final] done."""
    if callable(progress):
        yield progress
        return
    if not progress:
        yield lambda fraction: None
        return
    from rich.progress import BarColumn, TextColumn, TimeElapsedColumn
    from rich.progress import Progress as RichProgress

    bar = RichProgress(
        TextColumn("[bold]{task.description}"), BarColumn(),
        TextColumn("{task.percentage:>5.1f}% of {task.fields[t_final]:g} s"),
        TimeElapsedColumn(), console=stderr_console(),
    )  # fmt: skip
    with bar:
        task = bar.add_task(f"{name} (compiling on first use)", total=1.0, t_final=t_final)
        yield lambda fraction: bar.update(task, completed=fraction, description=name)


@contextlib.contextmanager
def group_bars(
    names: Sequence[str], progress: bool | Callable[[str, float], None]
) -> Iterator[tuple[Callable[[str], None], Callable[[str, float], None]]]:
    """One bar per run of a group (a comparison: one per controller); yields (on_start(name),
    on_progress(name, fraction))."""
    if callable(progress):
        yield (lambda name: None), progress
        return
    if not progress:
        yield (lambda name: None), (lambda name, fraction: None)
        return
    from rich.progress import BarColumn, TextColumn, TimeElapsedColumn
    from rich.progress import Progress as RichProgress

    bar = RichProgress(
        TextColumn("[bold]{task.description}"), BarColumn(),
        TextColumn("{task.percentage:>5.1f}%"), TimeElapsedColumn(), console=stderr_console(),
    )  # fmt: skip
    with bar:
        tasks = {n: bar.add_task(f"{n} (waiting)", total=1.0, start=False) for n in names}

        def on_start(name: str) -> None:
            bar.start_task(tasks[name])
            bar.update(tasks[name], description=f"{name} (compiling on first use)")

        def on_progress(name: str, fraction: float) -> None:
            bar.update(tasks[name], completed=fraction, description=name)

        yield on_start, on_progress


@contextlib.contextmanager
def count_bars(
    progress: bool | Callable[[str, int, int], None],
) -> Iterator[Callable[[str, int, int], None]]:
    """Bars over counted steps (the runs of a Monte Carlo), one per `what`, added as the steps
    come; yields on_step(what, k, n) for step k (from 0) of n. Closed on leaving, errors too."""
    if callable(progress):
        yield progress
        return
    if not progress:
        yield lambda what, k, n: None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
    from rich.progress import Progress as RichProgress

    bar = RichProgress(TextColumn("[bold]{task.description}"), BarColumn(),
                       MofNCompleteColumn(), TimeElapsedColumn(),
                       console=stderr_console())  # fmt: skip
    with bar:
        tasks: dict[str, Any] = {}

        def on_step(what: str, k: int, n: int) -> None:
            if what not in tasks:
                tasks[what] = bar.add_task(what, total=n)
            bar.update(tasks[what], completed=k + 1)

        yield on_step


@contextlib.contextmanager
def sweep_bar(
    name: str, progress: bool | Callable[[Any], None]
) -> Iterator[tuple[Callable[[int, int], None], Callable[[Any], None]]]:
    """A bar over the runs of a sweep: completed/total, failed, runs per second, time left;
    yields (on_start(total, done), on_chunk(chunk result))."""
    if callable(progress):
        yield (lambda total, done: None), progress
        return
    if not progress:
        yield (lambda total, done: None), (lambda res: None)
        return
    import time

    from rich.progress import BarColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn
    from rich.progress import Progress as RichProgress

    bar = RichProgress(
        TextColumn("[bold]{task.description}"), BarColumn(),
        TextColumn("{task.completed}/{task.total} runs"),
        TextColumn("failed {task.fields[failed]}"),
        TextColumn("{task.fields[rate]} runs/s"),
        TimeElapsedColumn(), TimeRemainingColumn(), console=stderr_console(),
    )  # fmt: skip
    state: dict[str, Any] = {"task": None, "failed": 0, "t0": 0.0, "new": 0}

    def on_start(total: int, done: int) -> None:
        state["t0"] = time.perf_counter()
        state["task"] = bar.add_task(name, total=total, completed=done, failed=0, rate="-")

    def on_chunk(res) -> None:
        n = res.data.sizes["run"]
        state["new"] += n
        state["failed"] += int((res.data.status.values != "ok").sum())
        rate = state["new"] / max(time.perf_counter() - state["t0"], 1e-9)
        bar.update(state["task"], advance=n, failed=state["failed"], rate=f"{rate:.2f}")

    with bar:
        yield on_start, on_chunk
