"""The MuJoCo body in the closed loop against the torque plant, 80 s `paper-sine` at 100 Hz, in
one process: first call (with compilation), run time (best of `repeats`), their ratio, and
where the MuJoCo run's time goes. (The host loop compiles its step again in every run,
sim/_host_loop.py `_HostRun._start`, so its "run" includes a compilation; the breakdown gives
the time without it.)

The torque plant's sampled run is one compiled `lax.scan` per 1,024 events (sim/_sampled.py);
the MuJoCo run goes through the host loop (sim/_host_loop.py): per event, one compiled call of
the step, host copies of the carry, and `MujocoWorld.step` of the four followers' bodies.

    python benchmarks/bench_mujoco.py [--horizon 80] [--friction 5] [--repeats 3] [--profile]

The breakdown wraps, for one more MuJoCo run, the compiled call of the step (timed until its
outputs are ready), `MujocoWorld.step` and the host loop's `chunk`; the rest of `chunk` is the
host copies of the carry, the record rows and the per-event Python. `--profile` adds
cProfile's top functions by own time. Run on demand (not part of the tests); numbers go to
docs/mujoco.md. Target (issue 24): MuJoCo at most 3x the torque plant's sampled run.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time
from collections import defaultdict

from phalanx._config import set_process_defaults

set_process_defaults()  # the XLA flags of the phalanx command

import jax

import phalanx as px
from phalanx._simulation import run_trajectory
from phalanx.plants import _mujoco
from phalanx.sim import _host_loop


def timed(built, repeats: int) -> tuple[float, float, object]:
    """(first call, best of `repeats` later calls, the trajectory)."""
    t0 = time.perf_counter()
    traj = run_trajectory(built)
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        traj = run_trajectory(built)
        best = min(best, time.perf_counter() - t0)
    return first, best, traj


FIRST = "first compiled call (trace, compile or cache)"


class Breakdown:
    """Seconds and calls per part of the host loop, by wrapping its functions in place."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._saved: list[tuple[object, str, object]] = []

    def _wrap(self, owner, name: str, label: str, block: bool = False, first: str = "") -> None:
        """Time owner.name under `label`; its first call under `first` when given."""
        original = getattr(owner, name)
        self._saved.append((owner, name, original))

        def timed_call(*args, **kwargs):
            t0 = time.perf_counter()
            out = original(*args, **kwargs)
            if block:
                jax.block_until_ready(out)
            key = first if first and not self.calls[first] else label
            self.seconds[key] += time.perf_counter() - t0
            self.calls[key] += 1
            return out

        setattr(owner, name, timed_call)

    def __enter__(self):
        self._wrap(_host_loop._HostRun, "chunk", "chunk")
        self._wrap(_mujoco.MujocoWorld, "step", "MujocoWorld.step")
        start = _host_loop._HostRun._start
        self._saved.append((_host_loop._HostRun, "_start", start))
        breakdown = self

        def start_and_wrap(run):
            t0 = time.perf_counter()
            start(run)
            breakdown.seconds["_start (trace, jit wrapper)"] += time.perf_counter() - t0
            breakdown._wrap(run, "program", "compiled call", block=True, first=FIRST)

        _host_loop._HostRun._start = start_and_wrap
        return self

    def __exit__(self, *exc) -> None:
        for owner, name, original in reversed(self._saved):
            setattr(owner, name, original)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--horizon", type=float, default=80.0, help="simulated seconds")
    p.add_argument("--rate", type=float, default=100.0, help="control rate [Hz]")
    p.add_argument("--friction", type=float, default=5.0, help="MuJoCo floor friction")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--profile", action="store_true", help="cProfile's top functions too")
    args = p.parse_args()
    base = [f"sim.t_final={args.horizon}", f"sim.control_rate={args.rate}"]
    torque = px.build(px.load_scenario("paper-sine", base))
    body = ["plant.kind=mujoco", f"plant.friction={args.friction}"]
    mujoco = px.build(px.load_scenario("paper-sine", [*base, *body]))
    t_first, t_best, t_traj = timed(torque, args.repeats)
    m_first, m_best, m_traj = timed(mujoco, args.repeats)
    ratio = m_best / t_best
    print(f"paper-sine, {args.horizon:g} s at {args.rate:g} Hz; MuJoCo friction {args.friction:g}")
    print(f"| plant | first call [s] | run, best of {args.repeats} [s] | plant steps |")
    print("|---|---|---|---|")
    print(f"| torque (scan) | {t_first:.2f} | {t_best:.3f} | {t_traj.num_steps} |")
    print(f"| mujoco (host loop) | {m_first:.2f} | {m_best:.3f} | {m_traj.num_steps} |")
    print(
        f"ratio mujoco / torque: {ratio:.1f}x; target <= 3x: {'met' if ratio <= 3 else 'NOT met'}"
    )

    with Breakdown() as b:
        t0 = time.perf_counter()
        run_trajectory(mujoco)
        total = time.perf_counter() - t0
    events = b.calls["compiled call"] + b.calls[FIRST]
    parts = ["compiled call", FIRST, "MujocoWorld.step"]
    inside = b.seconds["chunk"] - sum(b.seconds[k] for k in parts)
    print(f"\nbreakdown of one more MuJoCo run: {total:.3f} s, {events} events")
    print("| part | total [s] | share of the run | per event [us] |")
    print("|---|---|---|---|")
    rows = [(k, b.seconds[k]) for k in parts]
    rows.append(("rest of chunk: host copies, records, per-event Python", inside))
    rows.append(("_start (trace, jit wrapper)", b.seconds["_start (trace, jit wrapper)"]))
    rows.append(("outside chunk: event table, drive, record assembly", total - b.seconds["chunk"]))
    for name, s in rows:
        print(f"| {name} | {s:.3f} | {s / total:.0%} | {s / max(events, 1) * 1e6:.0f} |")
    warm = total - b.seconds[FIRST] - b.seconds["_start (trace, jit wrapper)"]
    print(
        f"without the first compiled call and _start (each run compiles its own program): "
        f"{warm:.3f} s, {warm / t_best:.1f}x the torque plant's run"
    )

    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        run_trajectory(mujoco)
        prof.disable()
        print("\ncProfile, one more MuJoCo run, top 20 by own time:")
        pstats.Stats(prof).sort_stats("tottime").print_stats(20)


if __name__ == "__main__":
    main()
