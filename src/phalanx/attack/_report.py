"""The files of `phalanx attack`: per controller KIND/attack.toml (the found attack as a
complete scenario), KIND/attack.nc (the optimisation history), the runs under each attack
(KIND/found.nc, best-sinusoid.nc, scenario.nc: what `phalanx report` of the folder shows),
figures; and report.md with the comparison, the attack's profile and the commands that
reproduce it."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ._study import ControllerStudy, attack_profile, comparison_table, write_history


def _fmt(v, digits: int = 5) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.{digits}g}" if isinstance(v, float) else str(v)


# the run under each attack a study compares, as a result file of KIND/
REPLAY_FILES = {"found": "found.nc", "best sinusoid": "best-sinusoid.nc", "scenario": "scenario.nc"}


def write_controller_files(
    out: Path, st: ControllerStudy, figure_format: str = "png"
) -> list[Path]:
    from ..io._atomic import write_text
    from ..io._results import save

    folder = out / st.kind
    folder.mkdir(parents=True, exist_ok=True)
    written = [write_text(folder / "attack.toml", st.synthesis.to_toml())]
    write_history(folder / "attack.nc", st.synthesis)
    written.append(folder / "attack.nc")
    for name, ds in st.datasets.items():
        written.append(save(ds, folder / REPLAY_FILES[name]))
    written += write_figures(folder, st, figure_format)
    return written


def write_figures(folder: Path, st: ControllerStudy, fmt: str = "png") -> list[Path]:
    import jax
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io._atomic import atomic_path

    s = st.synthesis
    reach = s.problem.reach
    paths = []
    # 1. the found attack next to the scenario's own, per channel
    ds_own = st.datasets["scenario"]
    n = len(reach.channels)
    fig, axes = plt.subplots(n, 1, figsize=(7.0, 1.3 * n + 0.6), sharex=True, squeeze=False)
    t = s.dataset.time.values
    own_signals = _own_channel_values(ds_own, s)
    for ax, channel, sig, own in zip(
        axes[:, 0], reach.channels, s.problem.signals(s.z), own_signals, strict=True
    ):
        ax.plot(t, inside_reach(t, np.asarray(jax.vmap(sig)(t)), reach), lw=0.8, label="found")
        ax.axvspan(reach.t_start, reach.t_end, color="C3", alpha=0.06, lw=0)
        if own is not None:  # on its own run's times: the found attack's run may have broken
            ax.plot(ds_own.time.values, own, lw=0.8, ls="--", color="0.4",
                    label="scenario's attack")  # fmt: skip
        ax.set_ylabel(channel.label, fontsize=8)
    axes[0, 0].legend(loc="upper right", fontsize=7, ncols=2)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(f"{st.kind}: found attack ({s.problem.budget.describe()})", fontsize=9)
    paths.append(_save(fig, folder / f"fig_attack.{fmt}", atomic_path))
    # 2. the formation errors under the found attack, the best sinusoid and the scenario's
    f = s.dataset.sel(robot=s.dataset.robot[s.dataset.leader >= 0])
    robots = [int(r) for r in f.robot.values]
    fig, axes = plt.subplots(
        len(robots), 1, figsize=(7.0, 1.2 * len(robots) + 0.6), sharex=True, squeeze=False
    )
    styles = {"found": ("C3", "-"), "best sinusoid": ("C0", "--"), "scenario": ("0.4", ":")}
    for name, ds in st.datasets.items():
        ff = ds.sel(robot=ds.robot[ds.leader >= 0])
        color, ls = styles[name]
        for ax, rid in zip(axes[:, 0], robots, strict=True):
            ax.plot(ff.time, ff.e1.sel(robot=rid), color=color, ls=ls, lw=0.8, label=name)
            ax.set_ylabel(f"e1, robot {rid} [m]", fontsize=8)
    axes[0, 0].legend(loc="upper right", fontsize=7, ncols=3)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(f"{st.kind}: formation error e1 under each attack", fontsize=9)
    paths.append(_save(fig, folder / f"fig_errors.{fmt}", atomic_path))
    # 3. the objective per iteration and restart
    fig, ax = plt.subplots(figsize=(5.0, 3.0))
    plot_history(ax, s.history, st.sinusoid.value)
    ax.set_ylabel(f"{s.objective.name} [{s.objective.unit}]")
    fig.tight_layout()
    paths.append(_save(fig, folder / f"fig_history.{fmt}", atomic_path))
    return paths


def inside_reach(t: np.ndarray, values: np.ndarray, reach) -> np.ndarray:
    """An attack channel's values where the attack acts (t in [t_start, t_end)), NaN elsewhere:
    drawn so, the curve ends at the window's end instead of dropping to zero there."""
    return np.where((t >= reach.t_start) & (t < reach.t_end), values, np.nan)


def plot_history(ax, history, sinusoid_value: float | None) -> None:
    """The objective against the iteration (whole numbers on the axis), one line per restart."""
    from matplotlib.ticker import MaxNLocator

    for r in range(history.sizes["restart"]):
        ax.plot(
            np.arange(1, history.sizes["iteration"] + 1),
            history.objective.isel(restart=r),
            marker=".",
            lw=0.8,
            label=f"restart {r + 1}",
        )
    if sinusoid_value is not None:
        ax.axhline(sinusoid_value, color="C0", ls="--", lw=0.8, label="best sinusoid")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("iteration")
    ax.legend(fontsize=7)


def _own_channel_values(ds_own, s) -> list[np.ndarray | None]:
    """The scenario's own false data on each reach channel's (first) link, from its run."""
    from ..network._attacks import FIELDS

    out: list[np.ndarray | None] = []
    parent = {e.follower: e.leader for e in s.problem.base.formation.edges}
    for channel in s.problem.reach.channels:
        rx = channel.receiver
        if rx is None:
            rx = min(f for f, lead in parent.items() if lead == channel.transmitter)
        if rx not in ds_own.robot.values:
            out.append(None)
            continue
        name = ("theta", "v", "w")[FIELDS.index(channel.field)]
        out.append(ds_own[f"attack_{name}"].sel(robot=rx).values)
    return out


def _save(fig, path: Path, atomic_path) -> Path:
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=150, format=path.suffix[1:])
    plt.close(fig)
    return path


def report_markdown(
    studies: Sequence[ControllerStudy],
    command: str,
    turn: tuple[float, float] | None = None,
    warm_start: bool = True,
) -> str:
    first = studies[0].synthesis
    p = first.problem
    warm = warm_start
    lines = [
        f"# Worst-case attack on {p.original.name}",
        "",
        f"`{command}`",
        "",
        f"- objective: {p.objective.describe()} [{p.objective.unit}]"
        + (" (the attacker minimises it)" if p.objective.sense < 0 else " (maximised)"),
        f"- budget: {p.budget.describe()}",
        f"- reach: {', '.join(c.label for c in p.reach.channels)}; window "
        f"[{p.reach.t_start:g}, {p.reach.t_end:g}] s",
        f"- basis: {p.basis.name} ({_basis_text(p)}), "
        f"{first.history.sizes['restart']} restarts x {first.history.sizes['iteration']} "
        "iterations of Adam"
        + (", the first from the best sinusoid" if warm else ", all from random points"),
        *_stealth_lines(p),
        "",
        "## The found attack against the baselines",
        "",
        "Each value is the objective of a full run of the scenario, simulated as "
        "`phalanx run KIND/attack.toml` simulates it.",
        "",
        "| controller | attack | objective | found / this | detail |",
        "|---|---|---|---|---|",
    ]
    table = comparison_table(studies)
    for row in table.to_dict("records"):
        value = _fmt(row["objective"])
        if row["objective"] is None or (
            isinstance(row["objective"], float) and math.isnan(row["objective"])
        ):
            value = f"broke at {row['broke_at']:.2f} s" if row["broke_at"] else "-"
        lines.append(
            f"| {row['controller']} | {row['attack']} | {value} | "
            f"{_fmt(row['found / this'], 3)} | {row['detail']} |"
        )
    lines += [
        "",
        "## Ranking under each controller's worst known attack",
        "",
        "The worst of the found attack, the best sinusoid and random search; a formation that "
        "one of them breaks ranks below every formation that holds (the earlier break lower).",
        "",
    ]
    ranked = sorted(studies, key=lambda s: _rank_key(s))
    for k, st in enumerate(ranked, 1):
        name, v, broke = _worst_known(st)
        own = st.own.value
        if broke is not None:
            lines.append(f"{k}. {st.kind}: the formation breaks at {broke:.2f} s ({name})")
            continue
        deg = f", {v / own:.2f}x its error under the scenario's attack" if v and own else ""
        lines.append(f"{k}. {st.kind}: {_fmt(v)} {p.objective.unit} ({name}{deg})")
    lines += ["", "## What the found attack looks like", ""]
    for st in studies:
        prof = attack_profile(st.synthesis, turn)
        lines += [
            f"### {st.kind}",
            "",
            "| channel | " + " | ".join(next(iter(prof.values()))) + " |",
            "|---" * (1 + len(next(iter(prof.values())))) + "|",
        ]
        for label, row in prof.items():
            lines.append(f"| {label} | " + " | ".join(_fmt(v, 3) for v in row.values()) + " |")
        s = st.synthesis
        optimiser = (
            f"the optimiser scored it {_fmt(s.optimiser_value, 10)} (the objective with the "
            "stealth penalty)"
            if s.stealth is not None
            else f"the optimiser's differentiated solve gave {_fmt(s.optimiser_value, 10)} for "
            "the same attack (the solves step differently at the tolerance's scale)"
        )
        lines += [
            "",
            f"Replay: `phalanx run {st.kind}/attack.toml` gives {_fmt(s.value, 10)}; {optimiser}.",
            *([] if s.stealth is None else ["", _stealth_check(s.stealth)]),
            "",
            f"![attack]({st.kind}/fig_attack.png) ![errors]({st.kind}/fig_errors.png) "
            f"![history]({st.kind}/fig_history.png)",
            "",
        ]
    return "\n".join(lines) + "\n"


def _stealth_lines(p) -> list[str]:
    if p.stealth is None:
        return []
    return [
        f"- stealthy: the {p.stealth.detector} detector's statistic kept below its threshold "
        f"{p.stealth.threshold:.6g} at every sample (penalty weight {p.stealth.weight:g}, margin "
        f"{p.stealth.margin:.0%}); the baselines below are not constrained",
    ]


def _stealth_check(check) -> str:
    verdict = "raises no alarm" if check.alarms == 0 else f"raises {check.alarms} alarm(s)"
    return f"Its replay {verdict} (checked by simulation){'; ' + check.note if check.note else ''}."


def _worst_known(st: ControllerStudy) -> tuple[str, float | None, float | None]:
    """(which attack, its objective, when it broke the formation or None) of the most damaging
    of the found attack, the best sinusoid and random search."""
    s = st.synthesis
    found_broke = _history_break(s.history)
    candidates: list[tuple[str, float | None, float | None]] = [
        ("found", s.value, None if s.value is not None else found_broke)
    ]
    if s.value is not None and found_broke is not None:
        candidates.append(("an iterate of the search", None, found_broke))
    candidates += [(b.name, b.value, b.broke_at) for b in (st.sinusoid, st.random)]
    broken = [(t, c) for c in candidates if (t := c[2]) is not None]
    if broken:
        return min(broken, key=lambda tc: tc[0])[1]
    held = [(v, c) for c in candidates if (v := c[1]) is not None]
    if not held:
        return candidates[0]
    return max(held, key=lambda vc: s.objective.sense * vc[0])[1]


def _history_break(history) -> float | None:
    """The earliest time at which an iterate of the search broke the formation (None: none)."""
    if "broke_at" not in history:
        return None
    t = np.asarray(history.broke_at.values, dtype=float)
    t = t[np.isfinite(t)]
    return float(t.min()) if t.size else None


def _rank_key(st: ControllerStudy) -> tuple[int, float]:
    _, v, broke = _worst_known(st)
    if broke is not None:
        return (1, -broke)  # a broken formation ranks last, the earliest break lowest
    return (0, math.inf if v is None else st.synthesis.objective.sense * v)


def _basis_text(p) -> str:
    if p.basis.name == "spline":
        h, n = p.basis.layout(p.reach)
        return f"knots every {h:.4g} s, {n} values per channel"
    return f"{len(p.basis.frequencies(p.reach))} harmonics up to {p.basis.f_max:g} Hz"
